"""``nasfm record``: fly a controller in generated environments and save the demonstrations."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ..episodes.executor import ExecutorKind
from ..episodes.record import DEFAULT_CHUNK
from ..world.generate import ENV_TYPE_NAMES
from ._common import (
    choice,
    conditions_of,
    flight_option,
    latency_option,
    metavar,
    sensing_option,
    user_errors,
    wind_option,
)

__all__ = ["record"]

ALL_THESIS = "all-thesis"

#: ``--type`` choices: one generated type, or the whole thesis set.
TYPE_CHOICES = (*ENV_TYPE_NAMES, ALL_THESIS)


@user_errors
def record(
    env_type: str = typer.Option(
        ...,
        "--type",
        "-t",
        callback=choice(TYPE_CHOICES),
        metavar=metavar(TYPE_CHOICES),
        help=f"environment type, or '{ALL_THESIS}' for every type of the thesis into OUT/<TYPE>",
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", file_okay=False, help="folder of the episode files and manifest.json"
    ),
    count: int | None = typer.Option(
        None,
        "--count",
        "-n",
        min=1,
        help="environments (per type with all-thesis; default: the thesis's count of the type)",
    ),
    seed: int = typer.Option(0, "--seed", "-s", min=0, help="seed of the environment set"),
    controller: str | None = typer.Option(
        None,
        "--controller",
        "-c",
        help="NAME or NAME:ARGUMENT (default: straight for Collision, follow for Paths, "
        "expert otherwise)",
    ),
    workers: int | None = typer.Option(
        None, "--workers", "-w", min=1, help="parallel workers (default: every core)"
    ),
    executor: ExecutorKind = typer.Option(
        ExecutorKind.local, "--executor", "-e", help="local processes, or Ray"
    ),
    ray_address: str | None = typer.Option(
        None, "--ray-address", help="Ray cluster to use (default: a local Ray instance)"
    ),
    start: int = typer.Option(0, "--start", min=0, help="index of the first environment"),
    chunk: int = typer.Option(
        DEFAULT_CHUNK, "--chunk", min=1, help="environments flown together in one batched rollout"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summaries as JSON"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
    flight: str | None = flight_option(),
    sensing: str | None = sensing_option(),
    wind: str | None = wind_option(),
    latency: int | None = latency_option(),
) -> None:
    """Record demonstrations START … START+COUNT-1 of a type into OUT, one Parquet file each.

    Rerunning the same command resumes: episodes whose file exists and loads are
    kept, missing or damaged ones are recorded again. Files are written whole or
    not at all; OUT/manifest.json lists the episodes and their figures.
    """
    from ..episodes.executor import make_executor
    from ..episodes.record import RecordJob, record_many, thesis_jobs

    flown = conditions_of(flight, sensing, wind, latency)
    conditions = flown.conditions
    if env_type == ALL_THESIS:
        if controller is not None:
            raise ValueError(
                f"--controller does not apply to {ALL_THESIS} (each type has its default "
                "controller): record the types one by one to choose one"
            )
        if start != 0:
            raise ValueError(f"--start does not apply to {ALL_THESIS}")
        jobs = thesis_jobs(out, seed, count, conditions)
    else:
        from ..world.generate import DEFAULT_COUNTS

        n = count if count is not None else DEFAULT_COUNTS[env_type]
        jobs = [RecordJob(env_type, n, seed, out, controller, start, conditions)]
    pool = make_executor(executor, workers, ray_address)
    summaries = record_many(jobs, executor=pool, chunk=chunk, progress=not quiet)
    if as_json:
        print(json.dumps([s.as_dict() for s in summaries]))
        return
    _print_table(summaries)
    print(f"flown: {flown.summary}")


def _print_table(summaries) -> None:
    """One line per type: episodes (new = flown now, kept = already on disk) and figures."""
    print(
        f"{'type':<9} {'controller':<10} {'episodes':>8} {'new':>5} {'kept':>5} {'frames':>9} "
        f"{'metric':>6} {'contacts':>8}  outcomes"
    )
    for s in summaries:
        metric = "-" if s.mean_metric is None else f"{s.mean_metric:.4f}"
        outcomes = " ".join(f"{k.lower()} {v}" for k, v in s.outcomes.items())
        bad = f" ({s.corrupt} damaged files replaced)" if s.corrupt else ""
        print(
            f"{s.env_type:<9} {s.controller:<10} {s.episodes:>8} {s.recorded:>5} {s.skipped:>5} "
            f"{s.frames:>9,} {metric:>6} {s.contacts:>8}  {outcomes}{bad}"
        )
    wall = summaries[0].wall_s if summaries else 0.0
    total = sum(s.recorded for s in summaries)
    busy = sum(s.worker_s for s in summaries)
    folder = summaries[0].out_dir if len(summaries) == 1 else str(Path(summaries[0].out_dir).parent)
    under = {s.conditions for s in summaries} - {"ideal"}
    flown = f" under {', '.join(sorted(under))}" if under else ""
    print(f"recorded {total} episode(s) into {folder}{flown} in {wall:.1f} s "
          f"(workers busy {busy:.1f} s)")  # fmt: skip
