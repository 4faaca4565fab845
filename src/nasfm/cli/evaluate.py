"""``nasfm evaluate``: closed-loop evaluation of a stage's policies and the baselines."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import typer

from ..stages import POLICY_STAGES
from ._common import (
    choice,
    conditions_of,
    flight_option,
    latency_option,
    metavar,
    sensing_option,
    user_errors,
    warn,
    wind_option,
)

#: ``--stage`` choices.
STAGES = POLICY_STAGES


def _interval(value: float) -> str:
    """A ±95 % half-width, or "–" where one episode gives none."""
    return "–" if not math.isfinite(value) else f"{value:.3f}"


class _EpisodeProgress:
    """A progress bar over episodes: counts episodes that ended in each controller's rollout."""

    def __init__(self, total: int, enabled: bool) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self.bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("episodes"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
            disable=not enabled,
        )
        self.task = self.bar.add_task("evaluating", total=total)
        self._world: Any = None
        self._seen = 0

    def step(self, name: str, world: Any) -> None:
        if world is not self._world:
            self._world, self._seen = world, 0
        n = int(world.done.sum())
        if n > self._seen:
            self.bar.update(self.task, advance=n - self._seen, description=name)
            self._seen = n


@user_errors
def evaluate(
    stage: str = typer.Option(
        ..., "--stage", callback=choice(STAGES), metavar=metavar(STAGES), help="policy stage"
    ),
    envs: str | None = typer.Option(
        None, "--envs", help="comma-separated test environment types (default: the stage's)"
    ),
    models: Path | None = typer.Option(None, "--models", help="folder of trained models"),
    count: int | None = typer.Option(
        None, min=1, help="test environments per type (default: the thesis's split)"
    ),
    seed: int = typer.Option(0, help="seed of the environment generators"),
    baselines: str = typer.Option("expert,asfm,follow", help="comma-separated baselines"),
    no_ablations: bool = typer.Option(False, "--no-ablations", help="skip the ablations"),
    as_json: bool = typer.Option(False, "--json", help="print the summary rows as JSON"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
    flight: str | None = flight_option(),
    sensing: str | None = sensing_option(),
    wind: str | None = wind_option(),
    latency: int | None = latency_option(),
) -> None:
    """Fly every trained policy and the baselines in the test environments; tabulate."""
    from ..evaluation.controllers import stage_controllers
    from ..evaluation.evaluate import evaluate as run
    from ..evaluation.evaluate import summarise
    from ..stages import policy_stage
    from ..world.generate import ENV_TYPE_NAMES, split_specs

    flown = conditions_of(flight, sensing, wind, latency)
    conditions = flown.conditions
    st = policy_stage(stage)
    if models is not None and not models.is_dir():
        raise ValueError(f"{models}: no such model folder")
    types = [t.strip() for t in envs.split(",") if t.strip()] if envs else None
    for t in types or []:
        if t not in ENV_TYPE_NAMES:
            raise ValueError(f"--envs: {t!r} is not one of {', '.join(ENV_TYPE_NAMES)}")
    types = types or list(st.eval_types)
    specs = split_specs(types, "test", seed, count)
    wanted = tuple(b for b in baselines.split(",") if b)
    chosen = stage_controllers(
        stage, None if models is None else str(models), wanted, ablations=not no_ablations
    )
    if models is not None and len(chosen) == len([b for b in wanted if b in chosen]):
        warn(f"{models}: no policy-{stage}-*.npz model files: only the baselines are flown")
    ctrls = {name: spec.build for name, spec in chosen.items()}
    progress = _EpisodeProgress(len(specs) * len(ctrls), enabled=not (quiet or as_json))
    with progress.bar:
        rows, _ = run(specs, ctrls, on_step=progress.step, conditions=conditions)
    summary = [s | {"conditions": conditions.label} for s in summarise(rows)]
    if as_json:
        print(json.dumps(summary))
        return
    _print_table(f"{stage}, {conditions.label}", summary)
    print(f"flown: {flown.summary}")


def _print_table(stage: str, summary: list[dict[str, Any]]) -> None:
    """The summary as a table that wraps long names instead of cutting them."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"closed loop: stage {stage}")
    for col in ("type", "controller", "episodes", "metric", "±95%", "w/ contact", "contacts/min",
                "in C", "behind"):  # fmt: skip
        table.add_column(col, overflow="fold", min_width=12 if col == "controller" else None)
    for s in summary:
        table.add_row(s["env_type"], s["controller"], str(s["episodes"]),
                      f"{s['mean_metric']:.3f}", _interval(s["ci95"]),
                      str(s["episodes_with_contact"]), f"{s['contacts_per_min']:.2f}",
                      f"{s['frac_in_personal_space']:.3f}", f"{s['frac_behind']:.2f}")  # fmt: skip
    console = Console()
    console.print(table)
    social = Table(title=f"social-navigation metrics: stage {stage} (means over episodes)")
    for col in ("type", "controller", "success", "contacts person/obst./floor/bounds",
                "min/mean dist. companion m", "min dist. bystander m",
                "intimate/personal/social", "path m", "jerk m/s³", "min TTC s"):  # fmt: skip
        social.add_column(col)
    for s in summary:
        contacts = "/".join(str(int(s[f"contacts_{k}"]))
                            for k in ("person", "obstacle", "floor", "bounds"))  # fmt: skip
        zones = "/".join(f"{s[k]:.2f}" for k in ("frac_intimate", "frac_personal", "frac_social"))
        social.add_row(s["env_type"], s["controller"], f"{s['success_rate']:.2f}", contacts,
                       f"{s['min_companion_m']:.2f}/{s['mean_companion_m']:.2f}",
                       f"{s['min_bystander_m']:.2f}", zones, f"{s['path_length_m']:.1f}",
                       f"{s['mean_jerk_m_s3']:.1f}", f"{s['min_ttc_s']:.1f}")  # fmt: skip
    console.print(social)
