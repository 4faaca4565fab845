"""The thesis's learning tables (5.1, 5.2, 6.1-6.4) beside ours, in Markdown.

Input: metrics as written by :func:`nasfm.learn.train.train_all` —
``{model: {split: {metric: value}}}`` — for each (kind, stage). The thesis's MSE
units are not stated, so MSE is compared as skill over the naive model
(``1 - MSE / MSE_naive``); accuracy and the closed-loop metric are comparable
directly (SPEC §13).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..stages import STAGES, VARIANTS, Variant, among_variants
from ..world.generate import WAIT_RANGE
from .document import markdown_table
from .thesis import thesis_figures

__all__ = ["LEARNING_TABLES", "dagger_section", "learning_table", "learning_tables"]

PARTS = ("train", "val", "test")

#: (kind, stage) -> (thesis key, title, models in order).
LEARNING_TABLES: dict[tuple[str, str], tuple[str, str, tuple[str, ...]]] = {
    ("predictor", "paths"): (
        "table_5_1_path_prediction_mse",
        "Table 5.1 — human path prediction MSE",
        ("naive", "linear", "mlp3", "mlp5"),
    ),
    ("collision", "collision"): (
        "table_5_2_collision_accuracy_pct",
        "Table 5.2 — collision detection accuracy (%)",
        ("naive", "logistic", "mlp2", "mlp3"),
    ),
    ("policy", "AB"): (
        "table_6_1_policy_mse_AB_e-3",
        "Table 6.1 — policy MSE, stage AB",
        ("naive", "linear", "mlp3", "mlp5", "mlp3-wide"),
    ),
    ("policy", "D"): (
        "table_6_2_policy_mse_D_e-3",
        "Table 6.2 — policy MSE, stage D",
        ("naive", "linear", "mlp3", "mlp5", "mlp3-wide"),
    ),
    ("policy", "KL"): (
        "table_6_3_policy_mse_KL_e-3",
        "Table 6.3 — policy MSE, stage KL",
        ("naive", "linear", "mlp3", "mlp5", "mlp3-wide"),
    ),
    ("policy", "Lab"): (
        "table_6_4_policy_mse_Lab_e-3",
        "Table 6.4 — policy MSE, stage Lab",
        ("naive", "linear", "mlp3", "mlp5", "mlp3-wide"),
    ),
}


def _skill(mse: float, naive: float) -> float:
    return 1.0 - mse / naive if naive > 0 else float("nan")


def learning_table(
    kind: str, stage: str, metrics: Mapping[str, Mapping[str, Mapping[str, float]]]
) -> tuple[str, str]:
    """(title, Markdown) of one learning table, ours beside the thesis's."""
    key, title, models = LEARNING_TABLES[(kind, stage)]
    thesis = thesis_figures()[key]
    nan = float("nan")
    rows: list[list[Any]] = []
    if kind == "collision":
        header = ["model"] + [f"{p} acc % (ours)" for p in PARTS]
        header += [f"{p} acc % (thesis)" for p in PARTS]
        header += ["test precision", "test recall", "test ROC-AUC"]
        for m in models:
            ours = metrics.get(m, {})
            row: list[Any] = [m]
            row += [100.0 * ours[p]["accuracy"] if p in ours else nan for p in PARTS]
            row += [thesis.get(m, {}).get(p, nan) for p in PARTS]
            test = ours.get("test", {})
            row += [test.get("precision", nan), test.get("recall", nan), test.get("roc_auc", nan)]
            rows.append(row)
        return title, markdown_table(header, rows)
    ours_unit = "m²" if kind == "predictor" else "(m/s²)²"
    thesis_unit = "units not stated" if kind == "predictor" else "×1e-3, units not stated"
    header = ["model"] + [f"{p} MSE (ours, {ours_unit})" for p in PARTS] + ["test skill (ours)"]
    header += [f"{p} MSE (thesis, {thesis_unit})" for p in PARTS] + ["test skill (thesis)"]
    t_naive = thesis.get("naive", {})
    for m in models:
        ours = metrics.get(m, {})
        row = [m] + [ours[p]["mse"] if p in ours else nan for p in PARTS]
        test = ours.get("test", {})
        row.append(_skill(test["mse"], test["mse_naive"]) if test else nan)
        th = thesis.get(m, {})
        row += [th.get(p, nan) for p in PARTS]
        row.append(_skill(th.get("test", nan), t_naive.get("test", nan)) if th else nan)
        rows.append(row)
    note = (
        f"MSE units: ours {ours_unit}; the thesis does not state its units, so its MSE is "
        "compared through the skill (1 − MSE ÷ naive MSE, unitless)."
    )
    return title, markdown_table(header, rows) + f"\n\n{note}"


def learning_tables(
    all_metrics: Mapping[tuple[str, str], Mapping[str, Mapping[str, Mapping[str, float]]]],
) -> list[tuple[str, str]]:
    """Every learning table for which metrics exist, in the thesis's order."""
    return [
        learning_table(kind, stage, all_metrics[(kind, stage)])
        for kind, stage in LEARNING_TABLES
        if (kind, stage) in all_metrics
    ]


def _dagger_entries() -> tuple[str, ...]:
    """The keys of a stage's DAgger runs in its learning results (the variant table's)."""
    return tuple(dict.fromkeys(v.key for v in VARIANTS.values() if v.dagger))


def _variant(run: dict[str, Any]) -> str:
    """A DAgger run's variant name (its output says it)."""
    return run["variant"]


def _fit_lines(learned: dict[str, Any]) -> list[str]:
    """How well each DAgger policy fits what it was taught (none without the metrics)."""
    rows = [
        [k.split("-", 1)[1], _variant(v[entry]), v[entry]["samples"]["train"],
         v[entry]["metrics"]["train"]["skill"], v[entry]["metrics"]["val"]["skill"],
         v[entry]["history"][-1]["contacts"]]
        for k, v in learned.items()
        for entry in _dagger_entries() if "metrics" in v.get(entry, {}) and "samples" in v[entry]
    ]  # fmt: skip
    if not rows:
        return []
    header = ["stage", "variant", "train states (aggregate)", "skill on the aggregate",
              "skill on the val demonstrations",
              "contacts while flying, last iteration"]  # fmt: skip
    return [
        "**How well each DAgger policy fits what it was taught** (skill 1 − MSE ÷ naive MSE "
        "of the expert's labels; the aggregate holds the demonstrations and every state "
        "labelled while flying; the val demonstrations are the expert's own flights of the "
        "validation environments). The thesis's 3-layer size has 761 parameters on the 13 "
        "vertical features and 797 on the 15 full ones; the wide one 5,251 and 5,379.",
        "",
        markdown_table(header, rows),
        "",
    ]


def dagger_section(learned: dict[str, Any]) -> list[str]:
    """The DAgger section: one row per stage, variant and iteration (none without DAgger)."""
    rows = [
        [k.split("-", 1)[1], _variant(v[entry]), h["iteration"],
         h.get("conditions", "ideal"), h["beta"], h.get("noise", 0.0), h["labelled"],
         h["mean_metric"], h["contacts"]]
        for k, v in learned.items()
        for entry in _dagger_entries() if entry in v
        for h in v[entry].get("history", [])
    ]  # fmt: skip
    if not rows:
        return []
    header = ["stage", "variant", "iteration", "flown under", "beta", "noise m/s²",
              "labelled states", "metric while flying", "contacts while flying"]  # fmt: skip
    return [
        "## DAgger (beyond the thesis)",
        "",
        "The 3-layer policy flies train environments (the expert's share of the command is "
        "beta: one round mixed with the expert, then the policy alone, each later round on "
        "fresh environments); the automatic expert labels every state it visits, and the "
        "policy is fine-tuned on the demonstrations plus every state labelled so far. The row "
        "`mlp3-dagger` of the closed-loop tables is the result, `mlp3-wide-dagger` the same "
        "for the wide network (64 units per hidden layer, beyond the thesis's sizes; more "
        "rounds, as it keeps gaining from them) (`-dagger-dart` when noise "
        "of the standard deviation shown, m/s² per axis, was added to the command flown; the "
        "labels stay the expert's); `mlp3-dagger-robust` flew its rounds under the realistic "
        "conditions shown (Table 8.5 flies it); `mlp3-dagger-sensed` flew its rounds on the "
        "world sensed on board (range-sensor memory, camera tracks; the conditions shown), "
        "its labels the expert's from the truth (Table 8.5 flies it where the world is "
        "sensed). " + _waits_text() + " ".join(_among_text(a) for a in among_variants().values()),
        "",
        markdown_table(header, rows),
        "",
        *_fit_lines(learned),
        *_visited_lines(learned),
    ]


def _waits_text() -> str:
    """Which stages' DAgger rounds fly companions who stand, and for how long."""
    stages = [s for s in STAGES.values() if s.dagger_waits]
    if not stages:
        return ""
    lo, hi = WAIT_RANGE
    names = " and ".join(f"{s.name} ({', '.join(s.dagger_waits)})" for s in stages)
    return (f"In stage {names}, where the companion never stands, every second fresh "
            f"environment of each round has it stand {lo:g}–{hi:g} s at each goal but the last, "
            "so that the policies learn to hold still beside a standing person (Table 8.5's "
            "hold test flies them). ")  # fmt: skip


def _among_text(among: Variant) -> str:
    also = ", ".join(f"{n} fresh {t}" for t, n in among.among)
    return (
        f"`{among.name}` (beyond the thesis's protocol) is stage {among.stages[0]}'s "
        f"`{among.network}` taught the same way, each fresh round flying also {also} "
        f"environments (test types of the stage it does not train on; none of them a "
        "validation or test one): its rows are shown beside ours, never chosen as them."
    )


def _visited_lines(learned: dict[str, Any]) -> list[str]:
    """What the collision detector taught the visited states learned (none without it)."""
    visited = learned.get("collision-visited")
    if not visited:
        return []
    v = visited["visited"]
    ((name, new),) = visited["metrics"].items()
    old = learned.get("collision-collision", {}).get("metrics", {}).get("mlp2", {})

    def test(m: dict[str, Any]) -> str:
        t = m.get("test", {})
        return (f"accuracy {100 * t.get('accuracy', float('nan')):.1f} %, recall "
                f"{100 * t.get('recall', float('nan')):.1f} %")  # fmt: skip

    return [
        f"**The collision detector taught the states the policies visit** (`{name}`, the rows "
        f"`… w/ visited-state detector`): {v['samples']} states the DAgger policies visited "
        f"flying alone in {v['episodes']} train-type environments ({v['positives']} of them "
        "within 1 s before touching an obstacle, the floor or the bounds) joined the collision "
        "demonstrations; the thesis's detector, never shown the states of a policy flying "
        "clear beside a wall, foresaw collisions there and took over. On the collision test "
        f"split: `{name}` {test(new)}; the thesis's `mlp2` {test(old)}.",
        "",
    ]
