"""The report's Table 8.5 (beyond the thesis): every controller under realistic flight.

Reads the ``robustness`` rows of ``results.json`` (written by
:func:`nasfm.pipeline.robustness.robustness_by_stage`); flies nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..evaluation.controllers import is_learned
from ..evaluation.robustness import HOLD_SETTLE_S, HOLD_TYPE, HOLD_WAIT_S, HOLD_WALK_M
from .charts import save_png
from .document import markdown_table

__all__ = ["DRIFT_TARGET_M", "TARGETS", "drift_met", "robustness_section", "targets_met"]

#: m, the drift target: the drone wanders less than this while its person stands (the hold
#: test's largest ``wait_drift_m`` over its episodes; the realistic-flight issue's target)
DRIFT_TARGET_M = 0.3

#: (conditions, the share of its ``ideal`` metric the best learned controller must keep) —
#: with no episode with contact, on every type (the realistic-flight issue's targets)
TARGETS = (("quadrotor+mocap+gusts", 0.90), ("ardrone+onboard", 0.80),
           ("quadrotor+mocap+gusts+seen", 0.90), ("ardrone+onboard+seen", 0.80))  # fmt: skip

_HEADER = ["type", "controller", "conditions", "episodes", "metric", "±95%", "ratio to ideal",
           "w/ contact", "in C", "mean dist. m", "height err. m", "wait drift m",
           "min clearance m"]  # fmt: skip


def _finite(v: float) -> float | None:
    """A clearance, or None (shown "–") where nothing is near: no solid, no wall."""
    return v if v == v and abs(v) != float("inf") else None


def _rows(summary: Sequence[dict[str, Any]]) -> list[list[Any]]:
    return [
        [
            s["env_type"],
            s["controller"],
            s["conditions"],
            s["episodes"],
            s["mean_metric"],
            s["ci95"],
            s["ratio_to_ideal"],
            s["episodes_with_contact"],
            s["frac_in_personal_space"],
            s["mean_distance_m"],
            s["height_error_m"],
            s["wait_drift_m"],
            _finite(s["min_clearance_m"]),
        ]
        for s in summary
    ]


#: A row counts for a target only where it follows in the ideal simulator: at least this share
#: of the expert's ideal metric on the type (a ratio to a wrecked ideal score says nothing).
FOLLOWS = 0.5


def targets_met(summary: Sequence[dict[str, Any]], conditions: str, share: float) -> list[str]:
    """The learned rows that keep ``share`` of their ideal metric with no contact on every type
    (flown on every type of the study: a variant of one stage's policy is not), and follow in
    the ideal simulator there (:data:`FOLLOWS` of the expert's ideal metric)."""
    ideal = {(s.get("stage"), s["env_type"], s["controller"]): s["mean_metric"]
             for s in summary if s["conditions"] == "ideal"}  # fmt: skip

    def follows(g: dict[str, Any]) -> bool:
        expert = ideal.get((g.get("stage"), g["env_type"], "expert"))
        own = ideal.get((g.get("stage"), g["env_type"], g["controller"]), 0.0)
        return expert is None or own >= FOLLOWS * expert

    mine = [s for s in summary if s["conditions"] == conditions and is_learned(s["controller"])
            and s["env_type"] != HOLD_TYPE]  # fmt: skip
    by_row: dict[str, list[dict[str, Any]]] = {}
    for s in mine:
        by_row.setdefault(s["controller"], []).append(s)
    types = {s["env_type"] for s in mine}  # a row flown on some types only cannot meet it
    return [
        row
        for row, group in by_row.items()
        if {g["env_type"] for g in group} == types
        and all(
            g["ratio_to_ideal"] >= share and g["episodes_with_contact"] == 0 and follows(g)
            for g in group
        )  # fmt: skip
    ]


def drift_met(summary: Sequence[dict[str, Any]], conditions: str) -> tuple[list[str], dict]:
    """The learned rows that hold within :data:`DRIFT_TARGET_M` in the hold test under
    ``conditions`` (in every stage that flew them), and each row's largest drift there."""
    worst: dict[str, float] = {}
    for s in summary:
        v = s["wait_drift_m"]
        if s["env_type"] == HOLD_TYPE and s["conditions"] == conditions and v == v:
            worst[s["controller"]] = max(worst.get(s["controller"], 0.0), v)
    ok = [r for r, v in worst.items() if is_learned(r) and v < DRIFT_TARGET_M]
    return ok, worst


def _drift_lines(summary: Sequence[dict[str, Any]]) -> list[str]:
    md = []
    for cond in dict.fromkeys(s["conditions"] for s in summary):
        ok, worst = drift_met(summary, cond)
        learned = {r: v for r, v in worst.items() if is_learned(r)}
        if not learned:
            continue
        best = min(learned, key=learned.__getitem__)
        verdict = (f"met by {', '.join(f'`{r}`' for r in ok)}" if ok else
                   f"**not met**: the least is {learned[best]:.2f} m (`{best}`)")  # fmt: skip
        others = ", ".join(f"{r} {worst[r]:.2f} m" for r in ("expert", "asfm") if r in worst)
        tail = f" ({others})." if others else "."
        md.append(f"- Hold test under `{cond}`: the drone wanders < {DRIFT_TARGET_M} m while "
                  f"its person stands — {verdict}{tail}")  # fmt: skip
    return md


def _chart(path: Path, summary: Sequence[dict[str, Any]]) -> None:
    """Ratio to ideal per controller and conditions, averaged over types (a bar each)."""
    summary = [s for s in summary if s["env_type"] != HOLD_TYPE]
    conds = [c for c in dict.fromkeys(s["conditions"] for s in summary) if c != "ideal"]
    rows = list(dict.fromkeys(s["controller"] for s in summary))
    fig = Figure(figsize=(max(6.0, 0.9 * len(rows) + 3.5), 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    width = 0.8 / max(len(conds), 1)
    for j, c in enumerate(conds):
        vals = []
        for r in rows:
            xs = [s["ratio_to_ideal"] for s in summary
                  if (s["conditions"], s["controller"]) == (c, r)]  # fmt: skip
            xs = [x for x in xs if x == x]  # NaN where the ideal metric is missing
            vals.append(sum(xs) / len(xs) if xs else 0.0)
        ax.bar([i + (j - (len(conds) - 1) / 2) * width for i in range(len(rows))], vals, width,
               label=c)  # fmt: skip
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xticks(range(len(rows)), rows, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("metric / metric under ideal")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    save_png(fig, path)


def robustness_section(out: Path, summary: Sequence[dict[str, Any]]) -> list[str]:
    """The Markdown of Table 8.5 (a note when the run had no robustness study)."""
    md = ["## Robustness under realistic flight (Table 8.5, beyond the thesis)", ""]
    if not summary:
        return md + ["*(this run had no robustness study: `--robust-count 0`)*", ""]
    n = {s["episodes"] for s in summary}
    md += [
        "The thesis's policies failed where physics began (§8.2): slower and oscillating in "
        "Gazebo, a wrong height, a constant drift while the person stood still and no "
        "obstacle avoided on the real AR.Drone. Here the same controllers fly the same test "
        "environments under these conditions: `ideal` (the thesis's simulator), a quadrotor "
        "behind a cascaded autopilot with motion capture (`quadrotor+mocap`), the same in "
        "Dryden gusts, and the AR.Drone's velocity interface on drifting on-board odometry "
        "(`ardrone+onboard`); and the last two with the world sensed on board (`+seen`: the "
        "obstacles from a range sensor's short local memory instead of the map, the people "
        "from the camera's tracks, the companion by its tag), where `expert-sensed` (the "
        "expert planning on the sensed world) flies too; every realistic condition delays "
        "the command by one control "
        f"step. Episodes per row: {', '.join(str(v) for v in sorted(n))}. The last three "
        "columns measure the thesis's real-drone symptoms (see the glossary).",
        "",
    ]
    for cond, share in TARGETS:
        ok = targets_met(summary, cond, share)
        verdict = (f"met by {', '.join(f'`{r}`' for r in ok)}" if ok
                   else "**not met** by any learned row in this run")  # fmt: skip
        md.append(
            f"- Target under `{cond}`: a learned controller keeps ≥ {share:.0%} of its ideal "
            f"metric with no episode with contact on every type (where it follows in the ideal "
            f"simulator: ≥ {FOLLOWS:.0%} of the expert's metric there) — {verdict}."
        )
    if any(s["env_type"] == HOLD_TYPE for s in summary):
        md += [
            "",
            f"The rows of type `{HOLD_TYPE}` (stage AB, the open field's) are the hold test: in "
            "the open, nobody else around, the companion walks "
            f"{HOLD_WALK_M:g} m, stands {HOLD_WAIT_S:g} s and walks on; its "
            f"*wait drift* is how far the drone wanders from where it was {HOLD_SETTLE_S:g} s "
            "into the stand (the Lab waits' drift also holds what the controller means to do: "
            "the expert moves aside there for bots and walls).",
            "",
            *_drift_lines(summary),
        ]
    md.append("")
    png = out / "figures" / "robustness.png"
    _chart(png, summary)
    for stage in dict.fromkeys(s.get("stage", "") for s in summary):
        rows = [s for s in summary if s.get("stage", "") == stage]
        md += [f"### Stage {stage}", "", markdown_table(_HEADER, _rows(rows)), ""]
    md += [f"![ratio to ideal per controller and conditions](figures/{png.name})", ""]
    return md
