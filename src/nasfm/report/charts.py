"""Bar charts of the closed-loop results, ours beside the thesis's figures.

:func:`metric_chart` draws one stage's mean metric per type and controller with its
95 % interval (clipped to [0, 1], so inside the axes); where the thesis has a figure
for the same controller (expert, linear, mlp3, mlp5), a black tick spans exactly that
bar. :func:`summary_chart` draws every controller of every stage as its ratio to our
expert beside the thesis's ratios, and its success rate. Legends sit outside the axes.
PNGs on an Agg canvas (no global pyplot state), written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io_utils import atomic_path
from .thesis import thesis_closed_loop

__all__ = ["metric_chart", "save_png", "summary_chart"]

_THESIS_ROWS = ("expert", "linear", "mlp3", "mlp5")
_DPI = 110


def save_png(fig: Figure, path: Path) -> None:
    """Write a figure as a PNG, whole or not at all."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)


def _bars(
    ax: Any,
    by: dict,
    controllers: Sequence[str],
    types: Sequence[str],
    value,
    err,
    thesis: dict[str, dict[str, float]] | None,
) -> None:
    """Grouped bars (one group per type); ``thesis[controller][type]`` ticks over their bar."""
    x = np.arange(len(types))
    width = 0.84 / max(len(controllers), 1)
    colours = [f"C{i % 10}" for i in range(len(controllers))]
    hatches = ["", "//", "..", "xx"]
    ticked = False
    for i, c in enumerate(controllers):
        pos = x + (i - (len(controllers) - 1) / 2) * width
        vals = np.array([value(by[(t, c)]) if (t, c) in by else np.nan for t in types])
        yerr = np.array(
            [
                err(by[(t, c)], v) if (t, c) in by else (0.0, 0.0)
                for t, v in zip(types, vals, strict=True)
            ]
        ).T
        ax.bar(
            pos,
            vals,
            width,
            yerr=None if yerr.size == 0 else yerr,
            label=c,
            capsize=2,
            color=colours[i],
            hatch=hatches[(i // 10) % 4],
            edgecolor="white",
            lw=0.3,
            error_kw={"lw": 0.8},
        )
        if thesis is not None and c in thesis:
            ref = np.array([thesis[c].get(t, np.nan) for t in types])
            ax.hlines(
                ref,
                pos - width / 2,
                pos + width / 2,
                colors="black",
                lw=2.2,
                zorder=5,
                label=None if ticked else "thesis, same controller (tick over its bar)",
            )
            ticked = True
    ax.set_xticks(x, types)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _ci(s: dict[str, Any], v: float) -> tuple[float, float]:
    lo, hi = s.get("ci_low", np.nan), s.get("ci_high", np.nan)
    if lo != lo or hi != hi or v != v:
        return 0.0, 0.0
    return max(v - lo, 0.0), max(hi - v, 0.0)


def metric_chart(
    path: Path, summary: Sequence[dict[str, Any]], types: Sequence[str], title: str
) -> None:
    """One stage: mean metric per type and controller, 95 % interval, thesis ticks."""
    controllers = list(dict.fromkeys(s["controller"] for s in summary))
    by = {(s["env_type"], s["controller"]): s for s in summary}
    thesis = {k: v for k, v in thesis_closed_loop().items() if k in _THESIS_ROWS}
    fig = Figure(figsize=(max(7.0, 1.7 * len(types) + 5.5), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _bars(ax, by, controllers, types, lambda s: s["mean_metric"], _ci, thesis)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("mean proxemic metric (bars: 95 % CI)")
    ax.set_title(title)
    save_png(fig, path)


def summary_chart(path: Path, summary: Sequence[dict[str, Any]], types: Sequence[str]) -> None:
    """Every controller on every type: ratio to our expert (thesis ticks) and success rate."""
    controllers = list(dict.fromkeys(s["controller"] for s in summary))
    by = {(s["env_type"], s["controller"]): s for s in summary}
    expert = {t: by[(t, "expert")]["mean_metric"] for t in types if (t, "expert") in by}
    rows = thesis_closed_loop()
    thesis = {m: {t: rows[m][t] / rows["expert"][t] for t in rows["expert"]} for m in _THESIS_ROWS}

    def ratio(s: dict[str, Any]) -> float:
        e = expert.get(s["env_type"], np.nan)
        return s["mean_metric"] / e if e and e == e else np.nan

    fig = Figure(figsize=(max(9.0, 1.9 * len(types) + 6.0), 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1)
    _bars(top, by, controllers, types, ratio, lambda s, v: (0.0, 0.0), thesis)
    top.axhline(1.0, color="0.5", lw=0.6, ls=":")
    top.set_ylabel("mean metric ÷ our expert's")
    top.set_title(
        "every controller against the thesis: share of the expert's metric "
        "(thesis: its figure ÷ its expert's)"
    )
    top.set_ylim(0, max(1.3, np.nanmax([ratio(s) for s in summary] + [1.0]) * 1.05))
    _bars(
        bottom,
        by,
        controllers,
        types,
        lambda s: s.get("success_rate", np.nan),
        lambda s, v: (0.0, 0.0),
        None,
    )
    bottom.set_ylim(0, 1.05)
    bottom.set_ylabel("success rate")
    bottom.set_title(
        "success: companion at its goal, no contact, drone within 3.6 m (the thesis reports none)"
    )
    save_png(fig, path)
