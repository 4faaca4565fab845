"""The report's contact rates on fresh environments, with their 95 % intervals.

Reads the ``fresh`` rows of ``results.json`` (the headline's rows on environments no stage
trained, chose or was tested on: :mod:`nasfm.pipeline.fresh`); flies nothing. Ten test episodes
cannot show a rate of one in seven: each row's rate of episodes with a contact, and with a
person contact, is given with its Wilson interval
(:func:`~nasfm.evaluation.evaluate.rate_interval`), beside its test episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..evaluation.evaluate import rate_interval
from .charts import save_png
from .document import markdown_table

__all__ = ["fresh_section", "fresh_table"]

FIGURE = "fresh_contacts.png"
_HEADER = ["stage", "type", "controller", "fresh episodes", "w/ contact [95 % CI]",
           "w/ a person [95 % CI]", "metric", "test episodes w/ contact"]  # fmt: skip


def _rate(k: int, n: int) -> str:
    low, high = rate_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * low:.1f}, {100 * high:.1f}]" if n else "–"


def fresh_table(fresh: Sequence[dict[str, Any]], summary: Sequence[dict[str, Any]]) -> list[list]:
    """One table row per (stage, type, controller) of the fresh rows."""
    test = {(s["stage"], s["env_type"], s["controller"]): s for s in summary}
    rows = []
    for s in sorted(fresh, key=lambda s: (s["stage"], s["env_type"], s["controller"])):
        n = int(s["episodes"])
        t = test.get((s["stage"], s["env_type"], s["controller"]))
        rows.append([s["stage"], s["env_type"], f"`{s['controller']}`", n,
                     _rate(int(s["episodes_with_contact"]), n),
                     _rate(int(s.get("episodes_with_person", 0)), n),
                     f"{s['mean_metric']:.3f}",
                     "–" if t is None else f"{t['episodes_with_contact']}/{t['episodes']}",
                     ])  # fmt: skip
    return rows


def _figure(fresh: Sequence[dict[str, Any]], path: Path) -> None:
    """Per type, each row's rate of episodes with a contact and its 95 % interval."""
    rows = sorted(fresh, key=lambda s: (s["env_type"], s["controller"]))
    labels = [f"{s['env_type']}: {s['controller']}" for s in rows]
    n = np.array([s["episodes"] for s in rows], dtype=float)
    k = np.array([s["episodes_with_contact"] for s in rows], dtype=float)
    ci = np.array([rate_interval(int(a), int(b)) for a, b in zip(k, n, strict=True)])
    rate = k / n
    fig = Figure(figsize=(8, 0.3 * len(rows) + 1.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    y = np.arange(len(rows))
    ax.barh(y, 100 * rate, color="#888")
    ax.errorbar(100 * rate, y, xerr=100 * np.abs(ci.T - rate), fmt="none", color="black")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("episodes with a contact, % (95 % interval)")
    fig.tight_layout()
    save_png(fig, path)


def fresh_section(out: Path, fresh: Sequence[dict[str, Any]],
                  summary: Sequence[dict[str, Any]]) -> list[str]:  # fmt: skip
    """The section's Markdown lines (none when the run flew no fresh environments)."""
    if not fresh:
        return []
    _figure(fresh, out / FIGURE)
    return [
        "## Contact rates on fresh environments",
        "",
        "The headline's rows of each type (the expert, the thesis's method and our chosen "
        "rows) also flew fresh environments of the type: generated past every split, so no "
        "stage trained, chose or was tested on them. A rate from the few test episodes of a "
        "type is an anecdote; these rates come with their 95 % (Wilson) intervals.",
        "",
        markdown_table(_HEADER, fresh_table(fresh, summary)),
        "",
        f"![Contact rates on fresh environments]({FIGURE})",
        "",
    ]
