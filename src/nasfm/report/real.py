"""The report's real-people section: the predictor on real walkers and Table 8.6.

Reads ``results.json``'s ``real`` entry (written by :func:`nasfm.pipeline.real.real_people`)
and the predictor study's Markdown; flies nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..evaluation.controllers import is_learned
from ..people.transfer import transfer_table
from .document import markdown_table

__all__ = ["SIM_TYPE", "real_section"]

#: the simulated type the Real metric is compared with: people, no obstacles (stage KL)
SIM_TYPE = "L"
#: the share of its simulated metric the best learned controller must keep (the issue's target)
TARGET = 0.90

_HEADER = ["controller", "episodes", "metric", "±95%", "ratio to L", "w/ contact",
           "contacts with people", "min dist. bystander m", "mean dist. bystander m",
           "in companion's C", "success"]  # fmt: skip


def _rows(real: Sequence[dict[str, Any]], sim: dict[str, float]) -> list[list[Any]]:
    out = []
    for s in real:
        ref = sim.get(s["controller"])
        out.append([s["controller"], s["episodes"], s["mean_metric"], s["ci95"],
                    s["mean_metric"] / ref if ref else float("nan"), s["episodes_with_contact"],
                    int(s.get("contacts_person", 0)), s.get("min_bystander_m"),
                    s.get("mean_bystander_m"), s["frac_in_personal_space"],
                    s.get("success_rate")])  # fmt: skip
    return out


def real_section(real: dict[str, Any] | None, summary: Sequence[dict[str, Any]]) -> list[str]:
    """The Markdown of the section (one line when the run had no ``--people``)."""
    md = ["## Real people (Table 8.6 and the path predictor, beyond the thesis)", ""]
    if not real:
        return md + ["*(skipped: this run had no `--people PATH`)*", ""]
    sim = {s["controller"]: s["mean_metric"] for s in summary
           if s.get("stage") == "KL" and s["env_type"] == SIM_TYPE}  # fmt: skip
    rows = real["summary"]
    chosen = real["predictor"]
    md += [
        f"Data: `{real['people']}`. {len(real['envs'])} `Real` environments: a recorded walker "
        "is the companion, the people recorded around it the bots, everyone moving exactly "
        "along the recording (nobody saw a drone), no obstacles (the scenes carry no map). "
        f"The path predictor chosen on real scenes by the {chosen.get('rule', 'validation')}: "
        f"**{chosen['name']}** ({chosen['reason']}); the learned rows fly with it if it is "
        "constant velocity, else with their model folder's. 'ratio to L' is the row's metric "
        f"over the same row's on the simulated type {SIM_TYPE} (people, no obstacles).",
        "",
    ]
    good = [r[0] for r in _rows(rows, sim)
            if is_learned(r[0]) and r[4] == r[4] and r[4] >= TARGET and r[5] == 0]  # fmt: skip
    verdict = (f"met by {', '.join(f'`{g}`' for g in good)}" if good
               else "**not met** by any learned row in this run")  # fmt: skip
    md += [
        f"- Target: a learned controller keeps ≥ {TARGET:.0%} of its metric on {SIM_TYPE} with "
        f"no episode with contact — {verdict}.",
        "",
        "### Table 8.6 — controllers on Real environments",
        "",
        markdown_table(_HEADER, _rows(rows, sim)),
        "",
    ]
    if real.get("predictor_folds"):
        md += transfer_table(real["predictor_folds"])
        if chosen.get("file"):
            file = Path(real["predictor_report"]).parent / chosen["file"]
            md += [f"The chosen model: `{file}` (its weight in the metadata, `cv_blend`).", ""]
    study = Path(real.get("predictor_report", ""))
    if study.is_file():
        text = study.read_text().replace("## Path predictor", "### Path predictor", 1)
        md += [text, ""]
    return md
