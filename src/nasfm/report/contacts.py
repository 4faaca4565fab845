"""The report's contact analysis: where and how the policies touch things.

Every test episode row carries its contact onsets (:func:`nasfm.evaluation.contacts.
contact_events`: what was touched, whom, and the drone's state relative to the companion at
that frame). This section counts them per stage and controller — by kind, and for people by
whom (the companion or a bystander) — gives the median state at the person onsets, and draws
them around the companion: bearing from its walking direction (0° ahead, 90° beside, 180°
behind) against horizontal distance, for the thesis's method and for our best learned row by
itself (no safety filter). The figure is what decides the fixes: onsets close behind the
companion at cruise height say the policy creeps into the person it follows; onsets at
bystanders say it misjudges the crowd; onsets at obstacles say the avoidance is too weak.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..stages import POLICY_STAGES
from .charts import save_png
from .document import fmt, markdown_table

__all__ = ["contact_rows", "contact_section", "onset_figure"]

#: How an onset is classed (a person's onsets by whom), with its colour in the figure.
CLASSES = (
    ("companion", "tab:red"),
    ("bystander", "tab:orange"),
    ("obstacle", "tab:gray"),
    ("floor", "tab:brown"),
    ("bounds", "tab:blue"),
)


def onset_class(onset: dict[str, Any]) -> str:
    """``companion`` / ``bystander`` for a person contact, else the first thing touched."""
    if onset.get("person"):
        return str(onset["person"])
    return str(onset["kinds"]).split("+")[0]


def _median(values: list[float]) -> float:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    return float(np.median(v)) if v.size else float("nan")


def contact_rows(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (stage, controller) of rows that carry onsets: the episodes, the onsets per class
    and the median state at the person onsets (NaN where there are none)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in episodes:
        if "contact_onsets" in r:
            groups.setdefault((r["stage"], r["controller"]), []).append(r)
    out = []
    for (stage, controller), rs in groups.items():
        onsets = [o for r in rs for o in r["contact_onsets"]]
        person = [o for o in onsets if o.get("person")]
        row: dict[str, Any] = {"stage": stage, "controller": controller, "episodes": len(rs),
                               "touched": sum(1 for r in rs if r["contact_onsets"])}  # fmt: skip
        for name, _ in CLASSES:
            row[name] = sum(1 for o in onsets if onset_class(o) == name)
        for key in ("distance_m", "bearing_deg", "height_m", "closing_ms"):
            row[f"person_{key}"] = _median([o[key] for o in person])
        out.append(row)
    order = {s: i for i, s in enumerate(POLICY_STAGES)}
    return sorted(out, key=lambda r: (order.get(r["stage"], 99), r["controller"]))


def onset_figure(path: Path, panels: dict[str, list[dict[str, Any]]]) -> int:
    """Polar scatter of onsets around the companion, one panel per title; returns how many
    onsets had no bearing (the companion standing) and are left out."""
    fig = Figure(figsize=(4.2 * max(len(panels), 1) + 1.6, 4.4), layout="constrained")
    standing = 0
    for i, (title, onsets) in enumerate(panels.items()):
        ax = fig.add_subplot(1, len(panels), i + 1, projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)  # clockwise: the right side at +90°
        ax.set_thetamin(-180)
        ax.set_thetamax(180)
        for name, colour in CLASSES:
            sel = [o for o in onsets if onset_class(o) == name and math.isfinite(o["bearing_deg"])]
            theta = np.radians([o["bearing_deg"] for o in sel])
            r = [o["horizontal_m"] for o in sel]
            ax.scatter(theta, r, s=14, c=colour, label=name, alpha=0.8)
            ax.scatter(-theta, r, s=14, c=colour, alpha=0.25)  # mirrored: left and right alike
        standing += sum(1 for o in onsets if not math.isfinite(o["bearing_deg"]))
        ax.set_title(f"{title}\n({len(onsets)} onsets)", fontsize=9)
        ax.tick_params(labelsize=7)
    if panels:
        fig.axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.05, 1.0))
    save_png(fig, path)
    return standing


def contact_section(
    out: Path, episodes: Sequence[dict[str, Any]], chosen_alone: dict[str, dict[str, str]]
) -> list[str]:
    """The Markdown of the section (and its figure under ``out/figures``)."""
    rows = contact_rows(episodes)
    if not rows:
        return []
    header = ["stage", "controller", "episodes", "episodes touched", "companion", "bystander",
              "obstacle", "floor", "bounds", "person onsets: distance m", "bearing °",
              "height m", "closing m/s"]  # fmt: skip
    table = [
        [r["stage"], f"`{r['controller']}`", r["episodes"], r["touched"],
         *(r[name] for name, _ in CLASSES), fmt(r["person_distance_m"], 2),
         fmt(r["person_bearing_deg"], 0), fmt(r["person_height_m"], 2),
         fmt(r["person_closing_ms"], 2)]
        for r in rows
    ]  # fmt: skip

    def onsets(pick: Any) -> list[dict[str, Any]]:
        return [o for r in episodes if pick(r) for o in r.get("contact_onsets", [])]

    ours = {(st, row) for st, by in chosen_alone.items() for row in by.values()}
    panels = {
        "thesis's method (mlp3)": onsets(lambda r: r["controller"] == "mlp3"),
        "ours alone (best row without the filter)": onsets(
            lambda r: (r["stage"], r["controller"]) in ours
        ),
    }
    png = out / "figures" / "contact-onsets.png"
    standing = onset_figure(png, panels)
    return [
        "## Where the policies touch things (contact analysis)",
        "",
        "Every contact onset of the test episodes (a frame where the drone touches something it "
        "did not touch the frame before), counted by what was touched — a person split into "
        "the companion and bystanders — with the median state at the person onsets: distance "
        "from the drone to the companion's centre point, bearing from its walking direction "
        "(0° ahead, 90° beside, 180° behind), the drone's height and its closing speed toward "
        "the person touched.",
        "",
        markdown_table(header, table),
        "",
        "The onsets around the companion (angle: bearing, radius: horizontal distance in m; "
        "each onset drawn on both sides, the mirror faint; "
        f"{standing} onsets while the companion stood have no bearing and are left out):",
        "",
        f"![contact onsets around the companion](figures/{png.name})",
        "",
    ]
