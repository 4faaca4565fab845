"""The headline's rows on fresh environments: contact rates measured on many episodes.

Ten test episodes of a type cannot show a contact rate of one in seven. After the closed loop
has chosen (:mod:`.closed_loop`), every headline row of a type — the expert, the thesis's
method, our best row alone and over the braking filter, and the row taught among the type —
also flies ``count`` *fresh* environments of that type: generated with the run's seed at the
indices :func:`~nasfm.world.splits.fresh_indices` gives, past every split and every
environment a learning stage generates, so no stage trained, chose or was tested on them. The
report gives each row's rate of episodes with a contact (and with a person contact) with its
95 % interval (:func:`~nasfm.evaluation.evaluate.rate_interval`).

Each row of a stage is one piece of the stage runner, flown on the fresh environments of the
types where it is a headline row, cached like the closed loop's rows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..evaluation.controllers import stage_controllers
from ..sim.conditions import IDEAL, Conditions
from ..stages import POLICY_STAGES, STAGES
from ..world.generate import generate
from ..world.splits import fresh_indices
from .closed_loop import THESIS_METHOD_ROW, _pieces, run_rows
from .runner import Runner

__all__ = ["fresh_rows", "headline_row_types"]

#: The part of the episode rows flown on fresh environments (``row["part"]``).
PART = "fresh"


def headline_row_types(chosen_by: dict[str, dict[str, str]], types: tuple[str, ...],
                       rows: dict[str, Any]) -> dict[str, list[str]]:  # fmt: skip
    """``{row: [types]}``: the types on which each row stands in the headline (the expert
    and the thesis's method on all; each chosen row on the types it was chosen for)."""
    out: dict[str, list[str]] = {}
    for t in types:
        chosen = [by.get(t) for by in chosen_by.values()]
        for row in ("expert", THESIS_METHOD_ROW, *chosen):
            if row is not None and row in rows and t not in out.setdefault(row, []):
                out[row].append(t)
    return {row: ts for row, ts in out.items() if ts}


def fresh_rows(
    seed: int,
    count: int,
    models_dir: Path,
    chosen_by: dict[str, dict[str, dict[str, str]]],
    key: dict[str, Any],
    runner: Runner,
    conditions: Conditions = IDEAL,
) -> list[dict[str, Any]]:
    """The episode rows (``part`` ``"fresh"``) of every stage's headline rows on ``count``
    fresh environments per type (none with ``count`` 0).

    Args:
        seed: the run's seed (of the generators).
        count: fresh environments per type.
        models_dir: the folder of trained models.
        chosen_by: the closed loop's choices (``stage -> alone | filtered | among -> type ->
            row``).
        key: what the rows depend on besides the stage (the run's settings, model files).
        runner: the stage runner (cache, workers, log).
        conditions: what every row flies under.
    """
    if count <= 0:
        return []
    pieces = []
    for stage in POLICY_STAGES:
        rows = stage_controllers(stage, str(models_dir))
        stage_key = {**key, "models": str(key.get("models", {}).get(stage))}
        where = headline_row_types(chosen_by.get(stage, {}), STAGES[stage].eval_types, rows)
        for row, types in where.items():
            specs = [generate(t, i, seed) for t in types for i in fresh_indices(count)]
            pieces += _pieces(stage, PART, specs, {row: rows[row]}, stage_key)
    return [r for flown in run_rows(runner, pieces, seed, conditions) for r in flown]
