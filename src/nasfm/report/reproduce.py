"""The report of ``nasfm reproduce``: ``REPORT.md`` and ``index.html``, from the results on disk.

:func:`write_report` flies nothing: it reads ``OUT/results.json`` (written by
:func:`nasfm.pipeline.reproduce.reproduce`), the models under ``OUT/models``, the
datasets under ``OUT/cache/datasets``, the demonstrations under ``OUT/demos`` and the
showcase episodes under ``OUT/episodes``, and writes one Markdown document
(:mod:`.document`) as ``REPORT.md`` and its HTML rendering as ``index.html``, with
the figures under ``OUT/figures`` and the replay pages under ``OUT/replays``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..episodes.store import StoreError, load_episode
from ..evaluation.social import SOCIAL_KEYS
from ..io_utils import atomic_write_text
from ..learn.models import load_model
from ..stages import POLICY_STAGES, STAGES
from .charts import metric_chart, summary_chart
from .contacts import contact_section
from .document import fmt, markdown_table, render_html
from .figures import learning_figures
from .fresh import fresh_section
from .glossary import GLOSSARY
from .headline import headline
from .real import real_section
from .replay_3d import replay_html
from .replay_top_down import top_down_png
from .results import load_results
from .rl import rl_section
from .robustness import robustness_section
from .tables import dagger_section, learning_tables
from .thesis import thesis_closed_loop, thesis_figures

__all__ = [
    "closed_loop_table",
    "markdown_table",
    "thesis_closed_loop",
    "thesis_figures",
    "write_report",
]

_TITLES = {
    "AB": "Table 8.1 — A and B (stage AB)",
    "D": "Table 8.2 — D (stage D)",
    "KL": "Table 8.3 — L, M and C (stage KL)",
    "Lab": "Table 8.4 — Lab (stage Lab)",
}


def model_label(stem: str) -> str:
    """A model stem without a repeated word: ``collision-collision-mlp2`` -> ``collision-mlp2``."""
    kind, _, rest = stem.partition("-")
    stage, _, model = rest.partition("-")
    return f"{kind}-{model}" if stage == kind and model else stem


def _cell(s: dict[str, Any] | None) -> str:
    if s is None:
        return "–"
    ci = f"[{fmt(s.get('ci_low'), 2)}, {fmt(s.get('ci_high'), 2)}]"
    cell = f"{s['mean_metric']:.3f} {ci} · {s['episodes_with_contact']}/{s['episodes']} w/ contact"
    if "frac_braked" in s:  # over the safety filter: how often it overrode the policy
        cell += f" · braked {100 * s['frac_braked']:.1f} %"
    return cell


def closed_loop_table(
    summary: list[dict[str, Any]], types: Sequence[str]
) -> tuple[list[str], list[list[Any]]]:
    """Header and rows: mean metric per type for our controllers, then the thesis's rows."""
    ours: dict[str, dict[str, dict[str, Any]]] = {}
    for s in summary:
        ours.setdefault(s["controller"], {})[s["env_type"]] = s
    header = ["controller", *types]
    rows: list[list[Any]] = [
        [f"`{name}`", *[_cell(per.get(t)) for t in types]] for name, per in ours.items()
    ]
    thesis = thesis_closed_loop()
    for name in ("expert", "linear", "mlp3", "mlp5"):
        rows.append([f"thesis {name}", *[thesis[name].get(t, float("nan")) for t in types]])
    return header, rows


def _social_table(summary: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    keys = [k for k in SOCIAL_KEYS if k != "success"]
    header = [
        "type",
        "controller",
        "episodes",
        "success rate",
        "contacts: person",
        "obstacle",
        "floor",
        "bounds",
        "min dist. companion (m)",
        "mean dist. companion (m)",
        "min dist. bystander (m)",
        "mean dist. bystander (m)",
        "intimate < 0.45 m",
        "personal 0.45–1.2 m",
        "social 1.2–3.6 m",
        "bystander intimate",
        "bystander personal",
        "path length (m)",
        "jerk (m/s³)",
        "min TTC (s)",
    ]
    rows = [
        [
            s["env_type"],
            f"`{s['controller']}`",
            s["episodes"],
            s.get("success_rate"),
            *[int(s[k]) if k.startswith("contacts_") else s.get(k) for k in keys],
        ]
        for s in summary
        if "success_rate" in s
    ]
    return header, rows


def _details(summary: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    header = [
        "stage",
        "type",
        "controller",
        "episodes",
        "mean metric",
        "95 % CI (clipped)",
        "episodes w/ contact",
        "contacts/min",
        "time in C (share)",
        "mean dist. (m)",
        "jerk (m/s³)",
        "behind (share)",
        "beside (share)",
    ]
    rows = [
        [
            s.get("stage", ""),
            s["env_type"],
            f"`{s['controller']}`",
            s["episodes"],
            s["mean_metric"],
            f"[{fmt(s.get('ci_low'), 2)}, {fmt(s.get('ci_high'), 2)}]",
            s["episodes_with_contact"],
            s["contacts_per_min"],
            s["frac_in_personal_space"],
            s["mean_distance_m"],
            s["mean_jerk"],
            s["frac_behind"],
            s["frac_beside"],
        ]
        for s in summary
    ]
    return header, rows


def _training_rows(models_dir: Path) -> list[list[Any]]:
    """Per saved model: parameters, epochs and training wall time, from its own metadata."""
    rows = []
    for path in sorted(models_dir.glob("*.npz")):
        meta = load_model(path).metadata
        training = meta.get("training", {})
        seconds = training.get("wall_time_s", float("nan"))
        rows.append(
            [
                f"`{model_label(path.stem)}`",
                meta.get("parameters", "–"),
                training.get("epochs", "–"),
                seconds,
            ]
        )
    return rows


def _demo_table(demo_stats: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    per: dict[str, dict[str, Any]] = {}
    for d in demo_stats:
        row = per.setdefault(
            d["env_type"],
            {
                "episodes": 0,
                "frames": 0,
                "contacts": 0,
                "metric_sum": 0.0,
                "controller": d["controller"],
                "seconds": 0.0,
            },
        )
        row["episodes"] += d["episodes"]
        row["frames"] += d["frames"]
        row["contacts"] += d["contacts"]
        row["metric_sum"] += (d["mean_metric"] or 0.0) * d["episodes"]
        row["seconds"] += d["worker_s"]
    header = [
        "type",
        "controller",
        "episodes",
        "minutes of flight",
        "mean metric",
        "contacts",
        "worker seconds (first compile included)",
    ]
    rows = [
        [
            t,
            r["controller"],
            r["episodes"],
            r["frames"] / 30 / 60,
            r["metric_sum"] / max(r["episodes"], 1),
            r["contacts"],
            r["seconds"],
        ]
        for t, r in per.items()
    ]
    return header, rows


def _closed_loop_section(out: Path, summary: list[dict[str, Any]]) -> list[str]:
    md = [
        "## Closed loop (Tables 8.1–8.4)",
        "",
        "Mean metric over the test episodes [95 % interval, clipped to [0, 1]] · episodes "
        "with any contact / episodes. The rows named after a model fly it as the thesis did "
        "(learned path predictor and collision override, no safety filter); the variants of "
        "the best policy drop the predictor or the override or add the braking safety "
        "filter (ours). In the charts a black tick over a bar is the thesis's figure for "
        "that bar's controller.",
        "",
    ]
    for stage in POLICY_STAGES:
        types = STAGES[stage].eval_types
        sub = [s for s in summary if s.get("stage") == stage]
        if not sub:
            continue
        png = out / "figures" / f"metric-{stage}.png"
        metric_chart(png, sub, types, _TITLES[stage])
        md += [
            f"### {_TITLES[stage]}",
            "",
            markdown_table(*closed_loop_table(sub, types)),
            "",
            f"![{_TITLES[stage]}](figures/{png.name})",
            "",
        ]
    return md


def _social_section(out: Path, summary: list[dict[str, Any]]) -> list[str]:
    types = [t for st in POLICY_STAGES for t in STAGES[st].eval_types]
    types = [t for t in types if any(s["env_type"] == t for s in summary)]
    png = out / "figures" / "summary.png"
    summary_chart(png, summary, types)
    return [
        "## Social-navigation metrics",
        "",
        "The figures the social-navigation literature reports (SocNavBench, HuNavSim, "
        "CrowdNav; Francis et al. 2023), per type and controller over the test episodes: "
        "means over episodes, contacts summed (onsets, by what was touched). See the "
        "glossary for each column.",
        "",
        markdown_table(*_social_table(summary)),
        "",
        f"![every controller against the thesis](figures/{png.name})",
        "",
    ]


def _learning_section(out: Path, learned: dict[str, Any]) -> list[str]:
    md = ["## Learning (Tables 5.1, 5.2, 6.1–6.4)", ""]
    metrics = {tuple(k.split("-", 1)): v["metrics"] for k, v in learned.items()}
    for title, table in learning_tables(metrics):
        md += [f"### {title}", "", table, ""]
    models_dir = out / "models"
    md += [
        "### Training time",
        "",
        markdown_table(["model", "parameters", "epochs", "seconds"], _training_rows(models_dir)),
        "",
    ]
    for caption, png in learning_figures(
        out / "figures", models_dir, out / "cache" / "datasets", out / "demos"
    ):
        md += [f"**{caption}**", "", f"![{caption}](figures/{png.name})", ""]
    md += dagger_section(learned) + rl_section(out, learned)
    return md


def _trajectory_section(out: Path, showcase: list[dict[str, Any]], replays: int) -> list[str]:
    md = [
        "## Trajectories",
        "",
        "The first test environment of each stage, flown by the expert, the thesis's method "
        "and our variant chosen on validation. Contacts are marked (✕) and counted in the "
        "titles; *companion reached* is the companion's outcome, not a success.",
        "",
    ]
    pages: dict[str, int] = {}
    for item in showcase:
        try:
            ep = load_episode(item["file"])
        except StoreError as exc:
            md += [f"*{item['row']} on {item['env']}: {exc}*", ""]
            continue
        ep = dataclasses.replace(ep, controller=item["row"])  # the row's name in the titles
        stem = Path(item["file"]).stem
        png = out / "figures" / f"top-{stem}.png"
        top_down_png(ep, png)
        link = ""
        if item["row"] != "expert" and pages.get(item["stage"], 0) < replays:
            page = out / "replays" / f"{stem}.html"
            replay_html(ep, page)
            pages[item["stage"]] = pages.get(item["stage"], 0) + 1
            link = f" — [3-D replay](replays/{page.name})"
        md += [
            f"### {item['env']}: `{item['row']}`{link}",
            "",
            f"![{stem}](figures/{png.name})",
            "",
        ]
    return md


def write_report(out: Path) -> None:
    """Write ``REPORT.md`` and ``index.html`` (and figures, replays) from ``out/results.json``."""
    results = load_results(out / "results.json")
    settings, summary, timings = results.settings, results.summary, results.timings_s
    answer, headline_md = headline(results)
    mode = "quick (small counts, few epochs)" if settings.quick else "full (thesis counts)"
    if settings.conditions != "ideal":  # the demonstrations, DAgger and Tables 8.1-8.4 flew so
        mode += (f"; flown under {settings.conditions} (demonstrations, DAgger and the "
                 "closed-loop tables)")  # fmt: skip
    n_test = sum(len(v) for v in results.test_envs.values())
    md = [
        "# NASFM reproduction report",
        "",
        answer,
        "",
        f"Run: {mode}; seed {settings.seed}; {settings.epochs} training epochs; "
        f"{n_test} test environments; wall time {sum(timings.values()):.0f} s before the "
        "report in the invocation that wrote it (a stage taken from the cache costs only its "
        "loading). Every figure below was produced by this run; the thesis's figures are "
        "printed beside ours. Terms, metric parameters and units: see the glossary at the "
        "end.",
        "",
        headline_md,
    ]
    md += _closed_loop_section(out, summary)
    md += _social_section(out, summary)
    alone = {st: by.get("alone", {}) for st, by in results.chosen_by.items()}
    md += contact_section(out, results.episodes, alone)
    md += fresh_section(out, results.fresh, summary)
    md += robustness_section(out, results.robustness)
    md += real_section(results.real, summary)
    md += _learning_section(out, results.learning)
    md += ["## Demonstrations", "", markdown_table(*_demo_table(results.demos)), ""]
    md += ["## Details per stage, type and controller", "", markdown_table(*_details(summary)), ""]
    md += _trajectory_section(out, [s.model_dump() for s in results.showcase], settings.replays)
    timing_rows = [[k, v] for k, v in timings.items()]
    md += ["## Wall time per stage", "",
           "Of the invocation that wrote this report: a stage taken from the cache (a resumed or "
           "repeated run) shows only the time to load it.", "",
           markdown_table(["stage", "seconds"], timing_rows), ""]  # fmt: skip
    md += ["## Glossary", ""] + [f"- **{term}**: {text}" for term, text in GLOSSARY] + [""]
    text = "\n".join(md)
    atomic_write_text(out / "REPORT.md", text)
    atomic_write_text(out / "index.html", render_html(text))
