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
    from ..evaluation.controllers import stage_controllers
    from ..evaluation.evaluate import evaluate as run
    from ..evaluation.evaluate import summarise
    from ..stages import policy_stage
    from ..world.generate import generate
    from ..world.splits import split_indices

    st = policy_stage(stage)
    if models is not None and not models.is_dir():
        raise ValueError(f"{models}: no such model folder")
    types = envs.split(",") if envs else list(st.eval_types)
    specs = [generate(t, i, seed) for t in types for i in split_indices(t, "test", count)]
    chosen = stage_controllers(
        stage,
        None if models is None else str(models),
        tuple(b for b in baselines.split(",") if b),
        ablations=not no_ablations,
    )
    ctrls = {name: spec.build for name, spec in chosen.items()}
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
    Console().print(table)
