"""``nasfm reproduce``: the whole pipeline from one command."""

from __future__ import annotations

from pathlib import Path

import typer

from ..config import FULL_RUN, QUICK_RUN
from ._common import (
    conditions_of,
    flight_option,
    latency_option,
    sensing_option,
    user_errors,
    wind_option,
)


@user_errors
def reproduce(
    quick: bool = typer.Option(False, "--quick", help="small counts, few epochs (minutes)"),
    out: Path = typer.Option(Path("report"), "--out", "-o", help="report folder"),
    seed: int = typer.Option(0, min=0, help="seed of the generators and the training"),
    workers: int | None = typer.Option(
        None,
        min=1,
        help="parallel workers: demonstrations, policies, DAgger, evaluation, robustness study "
        "(default: every core)",
    ),
    executor: str = typer.Option(
        "local",
        help="where the parallel pieces run (demonstrations, policies, DAgger runs, "
        "closed-loop and study rows): local processes, or ray (a local instance; on a "
        "cluster its workers must share the output folder)",
    ),
    epochs: int | None = typer.Option(
        None,
        min=1,
        help=f"training epochs (default: {FULL_RUN.epochs}, or {QUICK_RUN.epochs} with --quick)",
    ),
    per_split: str = typer.Option(
        ",".join(map(str, QUICK_RUN.per_split or ())),
        help="with --quick: environments per split (train,val,test) of each type",
    ),
    dagger: int | None = typer.Option(
        None,
        min=0,
        help=f"DAgger iterations per stage (default: {FULL_RUN.dagger}, {FULL_RUN.dagger_wide} for "
        f"the wide policy, or {QUICK_RUN.dagger} with --quick; 0: none)",
    ),
    dart: float = typer.Option(
        0.0,
        min=0.0,
        help="noise injected into DAgger's flown commands, m/s² per axis (DART); "
        "> 0 trains the variant mlp3-dagger-dart",
    ),
    robust: bool | None = typer.Option(
        None,
        "--robust/--no-robust",
        help="also train mlp3-dagger-robust, DAgger flown under realistic flight on randomised "
        "vehicles, and mlp3-dagger-sensed, DAgger on what the drone senses (default: on, off "
        "with --quick)",
    ),
    eval_count: int | None = typer.Option(
        None, min=1, help="test environments per type (default: the thesis's split)"
    ),
    people: Path | None = typer.Option(
        None,
        "--people",
        help="a Stanford Drone Dataset folder: run the real-people stages "
        "(predictor on real walkers, Table 8.6); without it they are skipped",
    ),
    real_count: int | None = typer.Option(
        None,
        min=1,
        help=f"Real environments flown with --people (default: {QUICK_RUN.real_count} with "
        "--quick, else all)",
    ),
    robust_count: int | None = typer.Option(
        None,
        min=0,
        help="test environments per type of the robustness study (Table 8.5; "
        f"default: {FULL_RUN.robust_count}, or {QUICK_RUN.robust_count} with --quick; 0: none)",
    ),
    fresh: int | None = typer.Option(
        None,
        min=0,
        help="fresh environments per type the headline's rows also fly, for contact rates with "
        f"95 % intervals (default: {FULL_RUN.fresh}, or {QUICK_RUN.fresh} with --quick; 0: none)",
    ),
    rl_steps: int | None = typer.Option(
        None,
        min=0,
        help="env-steps of each stage's RL fine-tuning of mlp3-dagger (the row mlp3-dagger-rl; "
        f"default: {FULL_RUN.rl_steps:,}, or {QUICK_RUN.rl_steps:,} with --quick; 0: none)",
    ),
    flight: str | None = flight_option(),
    sensing: str | None = sensing_option(),
    wind: str | None = wind_option(),
    latency: int | None = latency_option(),
) -> None:
    """Regenerate the thesis end to end: demonstrations, datasets, models, evaluation, report."""
    from rich.console import Console

    from ..pipeline.reproduce import ReproduceSettings
    from ..pipeline.reproduce import reproduce as run

    split = _checked(people, executor, per_split)
    flown = conditions_of(flight, sensing, wind, latency)
    conditions = flown.conditions
    console = Console(stderr=True)
    settings = ReproduceSettings(
        out=out, quick=quick, seed=seed, per_split=split, epochs=epochs, eval_count=eval_count,
        workers=workers, executor=executor, dagger=dagger, dart=dart, robust=robust,
        robust_count=robust_count, people=people, real_count=real_count, fresh=fresh,
        rl_steps=rl_steps, conditions=conditions,
    )  # fmt: skip
    # said at once: the first stage's own line comes only when its episodes are recorded
    pool = "one worker per core" if workers is None else f"{workers} worker(s)"
    console.log(f"reproduce into {out}: {'quick' if quick else 'full'} run, seed {seed}, "
                f"{pool}; flown: {flown.summary}")  # fmt: skip
    console.log("demos: recording the demonstration sets not yet on disk")
    result = run(settings, log=lambda m: console.log(m))
    total = sum(result["timings_s"].values())
    print(f"report: {out / 'REPORT.md'} ({result['episodes']} evaluation episodes, {total:.0f} s)")


def _checked(people: Path | None, executor: str, per_split: str) -> tuple[int, int, int]:
    """The options checked together: one line naming the option that is wrong."""
    if people is not None and not people.is_dir():
        raise ValueError(f"--people: {people}: no such folder")
    if executor not in ("local", "ray"):
        raise ValueError(f"--executor: {executor!r} is not local or ray")
    try:
        split = tuple(int(v) for v in per_split.split(","))
    except ValueError:
        split = ()
    if len(split) != 3 or min(split) < 1:
        raise ValueError(f"--per-split: {per_split!r} is not three positive counts like 8,3,3")
    return split  # type: ignore[return-value]
