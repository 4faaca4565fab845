"""``nasfm evaluate``: closed-loop evaluation of a stage's policies and the baselines."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import user_errors


@user_errors
def evaluate(
    stage: str = typer.Option(..., "--stage", help="policy stage: AB, D, KL or Lab"),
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
) -> None:
    """Fly every trained policy and the baselines in the test environments; tabulate."""
    from ..evaluation.evaluate import STAGE_EVAL_TYPES, factories, stage_controllers, summarise
    from ..evaluation.evaluate import evaluate as run
    from ..world.generate import generate
    from ..world.splits import split_indices

    if stage not in STAGE_EVAL_TYPES:
        raise ValueError(f"--stage: {stage!r} is not one of {', '.join(STAGE_EVAL_TYPES)}")
    if models is not None and not models.is_dir():
        raise ValueError(f"{models}: no such model folder")
    types = envs.split(",") if envs else list(STAGE_EVAL_TYPES[stage])
    specs = [generate(t, i, seed) for t in types for i in split_indices(t, "test", count)]
    ctrls = factories(
        stage_controllers(
            stage,
            None if models is None else str(models),
            [b for b in baselines.split(",") if b],
            ablations=not no_ablations,
        )
    )
    rows, _ = run(specs, ctrls)
    summary = summarise(rows)
    if as_json:
        print(json.dumps(summary))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"closed loop: stage {stage}")
    for col in ("type", "controller", "episodes", "metric", "±95%", "w/ contact", "contacts/min",
                "in C", "behind"):  # fmt: skip
        table.add_column(col)
    for s in summary:
        table.add_row(s["env_type"], s["controller"], str(s["episodes"]),
                      f"{s['mean_metric']:.3f}", f"{s['ci95']:.3f}",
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
