"""The report's RL section: each stage's fine-tuning, its table and its learning curves.

Reads the RL entries of ``results.json``'s ``learning`` (the rows of the variant table
fine-tuned by reinforcement learning, :func:`~nasfm.stages.rl_variants`, as the pipeline's RL
stage left them: :mod:`nasfm.pipeline.rl`); flies nothing. Per PPO update the curve holds the
env-steps so far, the wall seconds, and the mean return, metric and contact rate of the
episodes that ended in it (None where none did: left out of the figure).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..stages import rl_variants
from .charts import save_png
from .document import fmt, markdown_table

__all__ = ["rl_runs", "rl_section"]

FIGURE = "figures/rl_curves.png"
#: The curve's values drawn, with their axis labels.
_PANELS = (("return", "episode return"), ("metric", "episode metric"),
           ("contact_rate", "episodes with a contact"))  # fmt: skip
_HEADER = ["stage", "variant", "env-steps", "updates", "wall s", "return (first → last)",
           "metric (first → last)", "w/ contact (first → last)"]  # fmt: skip


def rl_runs(learning: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, dict[str, Any]]]:
    """(stage, the RL stage's output) of every fine-tuning in the learning results."""
    keys = [v.key for v in rl_variants().values()]
    return [(name.split("-", 1)[1], entry[k]) for name, entry in sorted(learning.items())
            if name.startswith("policy-") for k in keys if "curve" in entry.get(k, {})]  # fmt: skip


def _ends(curve: list[dict[str, Any]], field: str) -> str:
    values = [r[field] for r in curve if r.get(field) is not None]
    return f"{fmt(values[0], 3)} → {fmt(values[-1], 3)}" if values else "–"


def _figure(runs: list[tuple[str, dict[str, Any]]], path: Path) -> None:
    """Return, metric and contact rate against env-steps (top) and wall seconds (bottom)."""
    fig = Figure(figsize=(10, 5.5))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(_PANELS), squeeze=False)
    for stage, run in runs:
        curve = run["curve"]
        x = {"env-steps": [r["env_steps"] for r in curve], "wall s": [r["wall_s"] for r in curve]}
        for col, (field, label) in enumerate(_PANELS):
            y = np.array([np.nan if r.get(field) is None else r[field] for r in curve])
            for row, (xlabel, xs) in enumerate(x.items()):
                ax = axes[row][col]
                ax.plot(xs, y, marker=".", label=f"{stage}: {run['variant']}")
                ax.set_xlabel(xlabel)
                ax.set_ylabel(label)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)


def rl_section(out: Path, learning: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The section's Markdown lines (none when the run fine-tuned nothing)."""
    runs = rl_runs(learning)
    if not runs:
        return []
    _figure(runs, out / FIGURE)
    rows = [[stage, f"`{run['variant']}`", f"{run['curve'][-1]['env_steps']:,}",
             len(run["curve"]), f"{run['seconds']:.0f}", _ends(run["curve"], "return"),
             _ends(run["curve"], "metric"), _ends(run["curve"], "contact_rate")]
            for stage, run in runs]  # fmt: skip
    return [
        "### RL fine-tuning (beyond the thesis)",
        "",
        "Each stage's DAgger policy fine-tuned by PPO in the batched simulator (a residual on "
        "the frozen policy, folded into one network of the same file format), among the "
        "stage's own train types with passers-by and standing companions, the ideal "
        "simulator, each environment first flown by the DAgger policy for a random part of an "
        "episode. Return, metric and contact rate are those of the training episodes that "
        "ended in each update (with the action noise of training; the closed-loop tables fly "
        "the mean).",
        "",
        markdown_table(_HEADER, rows),
        "",
        f"![RL learning curves]({FIGURE})",
        "",
    ]
