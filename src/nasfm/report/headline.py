"""The report's headline: does the learned drone work as well as the thesis's?

Per environment type, three rows scored on the *test* episodes:

- **the thesis's method** — the 3-layer policy with the learned path predictor and
  the collision override, no safety filter (row ``mlp3`` of the closed-loop tables);
- **ours alone** — the learned row (any model and variant) *without* the braking safety
  filter with the best score on the type's *validation* episodes
  (:func:`nasfm.pipeline.closed_loop.choose`): what the learned policy does by itself;
- **ours + safety filter** — the best such row over the filter, with how often and how hard
  the filter overrode it, beside how often it brakes our expert itself (row
  ``expert + safety filter``): a policy that imitates the expert is not braked less than that.

On a type a policy variant was also taught among (:func:`~nasfm.stages.among_variants`,
beyond the thesis's protocol), a fourth row: that variant's best row without the filter.

Each row gives its contacts by kind (episodes with a contact with a person, an obstacle,
the floor, the bounds), so "safe by itself" is read off the second row.

Our expert (a privileged planner) and the thesis's (a person at a joystick) are
different, so absolute metrics of the two simulators do not compare; the
comparable figure is the **ratio to the expert**: the row's mean metric over the
test episodes divided by our expert's over the same episodes, beside the thesis's
3-layer ÷ its expert. Its 95 % interval is a paired percentile bootstrap over the
test environments (:func:`ratio_interval`). The verdict (:func:`verdict`):
*reached* when the whole interval lies at or above the thesis's ratio, *short*
when it lies below, *not distinguishable* otherwise (and with fewer than two
episodes, where there is no interval).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..evaluation.contacts import KIND_NAMES
from ..evaluation.controllers import FILTERED_EXPERT
from .document import fmt, markdown_table
from .results import Results
from .thesis import THESIS_METHOD_MODEL, thesis_closed_loop, thesis_ratio_to_expert

__all__ = ["VERDICT_RULE", "headline", "ratio_interval", "verdict"]

#: Resamples of the bootstrap interval of the ratio to the expert.
BOOTSTRAP = 2000

VERDICT_RULE = (
    "**Verdict rule.** The ratio to the expert is the row's mean metric over the test "
    "episodes ÷ our expert's mean metric over the same episodes; its 95 % interval is a "
    f"paired percentile bootstrap ({BOOTSTRAP} resamples of the test environments). "
    "*reached*: the whole interval is at or above the thesis's ratio (its 3-layer policy ÷ its "
    "expert); *short*: the whole interval is below it; *not distinguishable*: the interval "
    "holds it, or there are fewer than two test episodes. The verdict speaks of the metric "
    "only: the thesis reports no contacts, so success and contacts are shown beside it, not "
    "compared."
)


def ratio_interval(
    ours: np.ndarray, expert: np.ndarray, seed: int = 0
) -> tuple[float, float, float]:
    """(ratio, low, high): ``mean(ours) / mean(expert)`` and its 95 % paired bootstrap interval.

    Args:
        ours: (N,) per-episode mean metric of the row, one per test environment.
        expert: (N,) the expert's in the same environments, same order.
        seed: of the resampling.

    Returns:
        NaN bounds with fewer than two episodes; NaN everywhere without any.
    """
    ours, expert = np.asarray(ours, dtype=np.float64), np.asarray(expert, dtype=np.float64)
    n = len(ours)
    if n == 0 or expert.mean() <= 0:
        return float("nan"), float("nan"), float("nan")
    ratio = float(ours.mean() / expert.mean())
    if n < 2:
        return ratio, float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, n, size=(BOOTSTRAP, n))
    den = expert[idx].mean(axis=1)
    boot = ours[idx].mean(axis=1) / np.where(den > 0, den, np.nan)
    low, high = np.nanpercentile(boot, [2.5, 97.5])
    return ratio, float(low), float(high)


def verdict(low: float, high: float, thesis: float) -> str:
    """*reached*, *short* or *not distinguishable* (see :data:`VERDICT_RULE`)."""
    if low != low or high != high:
        return "not distinguishable"
    if low >= thesis:
        return "reached"
    if high < thesis:
        return "short"
    return "not distinguishable"


def _paired(episodes: Sequence[dict[str, Any]], stage: str, t: str, row: str) -> tuple:
    """Per-episode metrics of ``row`` and the expert on their common test environments."""

    def per_env(name: str) -> dict[str, float]:
        return {
            e["env_name"]: e["mean_metric"]
            for e in episodes
            if e.get("stage") == stage and e["env_type"] == t and e["controller"] == name
        }

    ours, expert = per_env(row), per_env("expert")
    common = sorted(set(ours) & set(expert))
    return np.array([ours[k] for k in common]), np.array([expert[k] for k in common])


THESIS_KIND = "thesis's method"
ALONE_KIND = "ours alone (no safety filter)"
FILTERED_KIND = "ours + safety filter"
AMONG_KIND = "taught among it too (beyond the thesis's protocol; no safety filter)"


def _ours(results: Results, stage: str, t: str) -> list[tuple[str, str | None]]:
    """Our rows of a type: the best learned row without and with the safety filter (the
    single best row of a results file written before the two were told apart)."""
    by = results.chosen_by.get(stage)
    if by is None:
        return [("ours (best variant)", results.chosen.get(stage, {}).get(t))]
    out = [(ALONE_KIND, by["alone"].get(t)), (FILTERED_KIND, by["filtered"].get(t))]
    among = by.get("among", {}).get(t)
    return out + [(AMONG_KIND, among)] if among else out


def contacts_by_kind(s: dict[str, Any]) -> str:
    """``person / obstacle / floor / bounds`` episodes with such a contact (– if unknown)."""
    if not all(f"episodes_with_{k}" in s for k in KIND_NAMES):
        return "–"
    return " / ".join(str(s[f"episodes_with_{k}"]) for k in KIND_NAMES)


def _braked(s: dict[str, Any], expert: dict[str, Any] | None = None) -> str:
    """How often and how hard the filter braked the row (and, given its filtered expert's
    summary, how often it braked the expert on the same episodes)."""
    if "frac_braked" not in s:
        return "–"
    out = f"{100 * s['frac_braked']:.1f} % · {s['mean_braking']:.3f} m/s²"
    if expert is not None and "frac_braked" in expert:
        out += f" (expert {100 * expert['frac_braked']:.1f} %)"
    return out


def _interval(s: dict[str, Any]) -> str:
    return f"{s['mean_metric']:.3f} [{fmt(s.get('ci_low'), 2)}, {fmt(s.get('ci_high'), 2)}]"


def headline_rows(results: Results) -> list[dict[str, Any]]:
    """One dict per (type, row kind) with the figures of the headline table."""
    thesis, thesis_ratio = thesis_closed_loop(), thesis_ratio_to_expert()
    summary = {(s["stage"], s["env_type"], s["controller"]): s for s in results.summary}
    val = {(s["stage"], s["env_type"], s["controller"]): s for s in results.validation}
    stage_of = {t: st for st, t, _ in summary}
    out = []
    for t in thesis["expert"]:
        stage = stage_of.get(t)
        if stage is None:
            continue
        for kind, row in ((THESIS_KIND, THESIS_METHOD_MODEL), *_ours(results, stage, t)):
            s = summary.get((stage, t, row)) if row else None
            if s is None:
                continue
            ratio, low, high = ratio_interval(*_paired(results.episodes, stage, t, row))
            v = val.get((stage, t, row))
            out.append(
                {
                    "type": t,
                    "kind": kind,
                    "row": row,
                    "s": s,
                    "ratio": ratio,
                    "low": low,
                    "high": high,
                    "thesis_metric": thesis[THESIS_METHOD_MODEL][t],
                    "thesis_ratio": thesis_ratio[t],
                    "expert": summary.get((stage, t, "expert")),
                    "filtered_expert": summary.get((stage, t, FILTERED_EXPERT)),
                    "thesis_expert": thesis["expert"][t],
                    "val": v,
                    "verdict": verdict(low, high, thesis_ratio[t]),
                }
            )
    return out


def _table(rows: list[dict[str, Any]]) -> str:
    header = [
        "type",
        "row",
        "controller",
        "test episodes",
        "metric [95 % CI]",
        "ratio to our expert [95 % CI]",
        "thesis 3-layer metric",
        "thesis ratio to its expert",
        "success rate",
        "episodes w/ contact",
        "of them: person / obstacle / floor / bounds",
        "safety filter braked (frames · mean; the expert's frames)",
        "validation (success, metric)",
        "verdict",
    ]
    table = []
    for r in rows:
        s, v = r["s"], r["val"]
        chosen_on = (
            "–"
            if v is None
            else f"{v.get('success_rate', float('nan')):.2f}, {v['mean_metric']:.3f}"
        )
        table.append(
            [
                r["type"],
                r["kind"],
                f"`{r['row']}`",
                s["episodes"],
                _interval(s),
                f"{fmt(r['ratio'], 2)} [{fmt(r['low'], 2)}, {fmt(r['high'], 2)}]",
                r["thesis_metric"],
                fmt(r["thesis_ratio"], 2),
                fmt(s.get("success_rate"), 2),
                f"{s['episodes_with_contact']}/{s['episodes']}",
                contacts_by_kind(s),
                _braked(s, r["filtered_expert"]),
                chosen_on,
                f"**{r['verdict']}**",
            ]
        )
    return markdown_table(header, table)


def _tally(rows: list[dict[str, Any]], kind: str) -> dict[str, int]:
    sel = [r for r in rows if r["kind"] == kind]
    out = {v: sum(r["verdict"] == v for r in sel) for v in ("reached", "not distinguishable",
                                                              "short")}  # fmt: skip
    out["types"] = len(sel)
    out["touched"] = sum(r["s"]["episodes_with_contact"] for r in sel)
    out["person"] = sum(r["s"].get("episodes_with_person", 0) for r in sel)
    out["episodes"] = sum(r["s"]["episodes"] for r in sel)
    return out


def _ours_sentence(o: dict[str, int], what: str) -> str:
    return (
        f"{what} reaches the thesis's share on {o['reached']} of {o['types']} types, falls short "
        f"on {o['short']}, cannot be told apart on {o['not distinguishable']}, and touched "
        f"something in {o['touched']} of {o['episodes']} test episodes (a person in "
        f"{o['person']})."
    )


def _answer(rows: list[dict[str, Any]], quick: bool) -> str:
    """The plain-language paragraph at the top of the report."""
    m = _tally(rows, THESIS_KIND)
    kinds = (ALONE_KIND, FILTERED_KIND, "ours (best variant)", AMONG_KIND)
    ours = [(k, _tally(rows, k)) for k in kinds]
    ours = [(k, o) for k, o in ours if o["types"]]
    if not m["types"] and not ours:
        return "No learned policy was evaluated, so this run cannot answer the question."
    per_type = max((r["s"]["episodes"] for r in rows), default=0)
    experts = {r["type"]: r for r in rows if r["expert"] is not None}
    better = sum(r["expert"]["mean_metric"] > r["thesis_expert"] for r in experts.values())
    what = {
        ALONE_KIND: "Our best learned policy by itself (no safety filter; chosen on validation "
        "episodes, scored on test)",
        FILTERED_KIND: "Over the braking safety filter, our best",
        "ours (best variant)": "Our best variant per type (chosen on validation episodes, "
        "scored on test)",
        AMONG_KIND: "Taught by DAgger among environments of the test type too, which the "
        "thesis keeps unseen (on "
        + ", ".join(sorted({r["type"] for r in rows if r["kind"] == AMONG_KIND}))
        + "; beyond its protocol, so never counted as ours above), our policy by itself",
    }
    text = (
        f"**Does the learned drone accompany its person as well as the thesis's did?** Flown as "
        f"the thesis flew it (3-layer policy, learned path predictor, collision override, no "
        f"safety filter), our policy keeps at least the thesis's share of its expert's score on "
        f"{m['reached']} of {m['types']} environment types, falls short on {m['short']} and "
        f"cannot be told apart on {m['not distinguishable']}; it touched something in "
        f"{m['touched']} of its {m['episodes']} test episodes (a person in {m['person']}). "
        + " ".join(_ours_sentence(o, what[k]) for k, o in ours)
        + f" Shares of each one's own expert's score are compared, not raw scores: our expert "
        f"is a privileged planner, not a person at a joystick, and scores higher than the "
        f"thesis's on {better} of {len(experts)} types, so the raw metrics of the two "
        f"simulators do not compare."
    )
    if quick or per_type < 10:
        text += (
            f" With at most {per_type} test episodes per type (a quick run), the intervals "
            "are wide and most verdicts cannot be firm."
        )
    return text


def headline(results: Results) -> tuple[str, str]:
    """(the plain-language answer, the headline section in Markdown)."""
    rows = headline_rows(results)
    experts = [
        f"{t}: ours {fmt(r['expert']['mean_metric'], 2) if r['expert'] else '–'} vs thesis "
        f"{r['thesis_expert']:.2f}"
        for t, r in {r["type"]: r for r in rows}.items()
    ]
    section = [
        "## The headline: the thesis's method and ours, alone and over the safety filter",
        "",
        "Each type has three rows scored on its test episodes: the thesis's method (the 3-layer "
        "policy with the learned path predictor and the collision override, no safety filter); "
        "our best learned row by itself, without the braking safety filter; and our best row "
        "over the filter, with how often (share of frames) and how hard (mean raise, m/s²) the "
        "filter overrode the policy, and in brackets how often it brakes our expert itself on "
        "the same episodes (row `expert + safety filter`): a policy that imitates the expert is "
        "not braked less than that. Ours are any learned model and variant, chosen on the "
        "type's validation episodes (the column *validation* gives their score there). The "
        "contacts are counted by kind: episodes that touched a person, an obstacle, the floor, "
        "the bounds. On a type that a policy variant was also taught among (by DAgger, on "
        "fresh environments of it: beyond the thesis's protocol, which keeps it unseen), a "
        "fourth row gives that variant's best row without the filter, chosen the same way; "
        "it is never one of ours.",
        "",
        _table(rows),
        "",
        VERDICT_RULE,
        "",
        "Mean metric of the experts (why ratios, not raw metrics, are compared): "
        + "; ".join(experts)
        + ".",
        "",
    ]
    return _answer(rows, results.settings.quick), "\n".join(section)
