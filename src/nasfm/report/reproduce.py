"""The report of ``nasfm reproduce``: ``REPORT.md`` and ``index.html`` with tables and figures."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from ..io_utils import atomic_path, atomic_write_text
from ..world.spec import EnvSpec

__all__ = ["closed_loop_table", "markdown_table", "thesis_figures", "write_report"]

#: Thesis tables that give the closed-loop metric of each environment type.
_CLOSED_LOOP = ("table_8_1_metric_A_B", "table_8_2_metric_D", "table_8_3_metric_L_M_C",
                "table_8_4_metric_Lab")  # fmt: skip


def thesis_figures() -> dict[str, Any]:
    """The thesis's tables (SPEC §13), shipped with the package."""
    text = resources.files("nasfm").joinpath("data/thesis_figures.json").read_text()
    return json.loads(text)


def thesis_closed_loop() -> dict[str, dict[str, float]]:
    """``{row: {env_type: metric}}`` over Tables 8.1–8.4; row ``best learned`` added."""
    figs = thesis_figures()
    rows: dict[str, dict[str, float]] = {}
    for key in _CLOSED_LOOP:
        for model, per_type in figs[key].items():
            rows.setdefault(model, {}).update(per_type)
    learned = [m for m in rows if m != "expert"]
    types = rows["expert"].keys()
    rows["best learned"] = {t: max(rows[m][t] for m in learned) for t in types}
    return rows


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        return "–" if v != v else f"{v:.{digits}f}"
    return str(v)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _cell(s: dict[str, Any] | None) -> str:
    if s is None:
        return "–"
    contact = f" [{s['episodes_with_contact']}/{s['episodes']} w/ contact]"
    return f"{s['mean_metric']:.3f} ± {_fmt(s['ci95'], 3)}" + contact


def closed_loop_table(
    summary: list[dict[str, Any]], types: Sequence[str]
) -> tuple[list[str], list[list[Any]]]:
    """Header and rows: mean metric per type for our controllers, then the thesis's rows."""
    ours: dict[str, dict[str, dict[str, Any]]] = {}
    for s in summary:
        ours.setdefault(s["controller"], {})[s["env_type"]] = s
    header = ["controller", *types]
    rows: list[list[Any]] = [
        [name, *[_cell(per.get(t)) for t in types]] for name, per in ours.items()
    ]
    thesis = thesis_closed_loop()
    for name in ("expert", "linear", "mlp3", "mlp5"):
        rows.append([f"thesis {name}", *[thesis[name].get(t, float("nan")) for t in types]])
    return header, rows


def the_bar(summary: list[dict[str, Any]]) -> list[list[Any]]:
    """Per type: our best learned policy vs the thesis's best learned and its expert."""
    thesis = thesis_closed_loop()
    learned = ("linear", "mlp3", "mlp5", "mlp3-dagger")
    rows = []
    for t in thesis["expert"]:
        cands = [
            s
            for s in summary
            if s["env_type"] == t
            and s["controller"].split(" ")[0] in learned
            and " w/o " not in s["controller"]
            and " with " not in s["controller"]
        ]
        if not cands:
            continue
        # the best without contact, else the best
        best = max(cands, key=lambda s: (s["episodes_with_contact"] == 0, s["mean_metric"]))
        reached = (
            best["mean_metric"] >= thesis["best learned"][t] and best["episodes_with_contact"] == 0
        )
        verdict = "reached" if reached else "NOT reached"
        if best["mean_metric"] >= thesis["best learned"][t] and best["episodes_with_contact"]:
            verdict += " (metric reached, but with contacts)"
        rows.append([t, best["controller"], best["mean_metric"], best["episodes_with_contact"],
                     thesis["best learned"][t], thesis["expert"][t], verdict])  # fmt: skip
    return rows


def _details(summary: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    header = ["stage", "type", "controller", "episodes", "mean metric", "95% CI",
              "episodes w/ contact", "contacts/min", "time in C", "mean dist (m)",
              "mean jerk (m/s³)", "behind", "beside"]  # fmt: skip
    rows = [
        [s.get("stage", ""), s["env_type"], s["controller"], s["episodes"], s["mean_metric"],
         s["ci95"], s["episodes_with_contact"], s["contacts_per_min"],
         s["frac_in_personal_space"], s["mean_distance_m"], s["mean_jerk"], s["frac_behind"],
         s["frac_beside"]]
        for s in summary
    ]  # fmt: skip
    return header, rows


def _bar_chart(path: Path, summary: list[dict[str, Any]], types: Sequence[str], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    controllers = list(dict.fromkeys(s["controller"] for s in summary))
    by = {(s["env_type"], s["controller"]): s for s in summary}
    thesis = thesis_closed_loop()
    x = np.arange(len(types))
    width = 0.8 / max(len(controllers), 1)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(types) + 3), 4))
    for i, c in enumerate(controllers):
        vals = [by[(t, c)]["mean_metric"] if (t, c) in by else np.nan for t in types]
        errs = [by[(t, c)]["ci95"] if (t, c) in by else 0.0 for t in types]
        errs = [0.0 if e != e else e for e in errs]
        ax.bar(x + (i - (len(controllers) - 1) / 2) * width, vals, width, yerr=errs, label=c,
               capsize=2)  # fmt: skip
    for name, marker in (("expert", "k_"), ("best learned", "r_")):
        ax.plot(x, [thesis[name].get(t, np.nan) for t in types], marker, markersize=30,
                markeredgewidth=2, linestyle="none", label=f"thesis {name}")  # fmt: skip
    ax.set_xticks(x, types)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("mean proxemic metric")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=3, loc="lower center")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _training_rows(models_dir: Path) -> list[list[Any]]:
    """Per saved model: parameters, epochs and training wall time, from its own metadata."""
    from ..learn.models import load_model

    rows = []
    for path in sorted(models_dir.glob("*.npz")):
        meta = load_model(path).metadata
        training = meta.get("training", {})
        seconds = training.get("wall_time_s", float("nan"))
        rows.append([path.stem, meta.get("parameters", "–"), training.get("epochs", "–"), seconds])
    return rows


def _demo_table(demo_stats: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    per: dict[str, dict[str, Any]] = {}
    for d in demo_stats:
        row = per.setdefault(d["env_type"], {"episodes": 0, "frames": 0, "contacts": 0,
                                             "metric_sum": 0.0, "controller": d["controller"],
                                             "seconds": 0.0})  # fmt: skip
        row["episodes"] += d["episodes"]
        row["frames"] += d["frames"]
        row["contacts"] += d["contacts"]
        row["metric_sum"] += (d["mean_metric"] or 0.0) * d["episodes"]
        row["seconds"] += d["worker_s"]
    header = ["type", "controller", "episodes", "minutes of flight", "mean metric", "contacts",
              "worker seconds"]  # fmt: skip
    rows = [
        [t, r["controller"], r["episodes"], r["frames"] / 30 / 60,
         r["metric_sum"] / max(r["episodes"], 1), r["contacts"], r["seconds"]]
        for t, r in per.items()
    ]  # fmt: skip
    return header, rows


def write_report(
    out: Path,
    settings: Any,
    eval_specs: dict[str, Sequence[EnvSpec]],
    rows: list[dict[str, Any]],
    summary: list[dict[str, Any]],
    learned: dict[tuple[str, str], dict[str, Any]],
    demo_stats: list[dict[str, Any]],
    timings: dict[str, float],
    models_dir: Path,
) -> None:
    """Write ``REPORT.md``, ``index.html``, ``results.json``, figures and replays under ``out``."""
    from ..episodes.store import save_episode
    from ..evaluation.controllers import stage_controllers
    from ..sim.rollout import rollout
    from ..stages import POLICY_STAGES, STAGES
    from .replay import replay_html, top_down_png
    from .tables import learning_tables

    figs = out / "figures"
    md = ["# NASFM reproduction report", ""]
    mode = "quick (small counts, few epochs)" if settings.quick else "full (thesis counts)"
    n_eval = sum(len(v) for v in eval_specs.values())
    md += [f"Run: {mode}; seed {settings.seed}; {settings.train_epochs} training epochs; "
           f"{n_eval} test environments; total wall time {sum(timings.values()):.0f} s.", "",
           "Every figure below was produced by this run; the thesis's figures are printed "
           "beside ours (its MSE units are not stated, so MSE is compared as skill over the "
           "naive model; accuracy and the metric compare directly).", ""]  # fmt: skip

    md += ["## The bar: best learned policy per type", "",
           markdown_table(["type", "our best", "metric", "episodes w/ contact",
                           "thesis best learned", "thesis expert", "verdict"],
                          the_bar(summary)), ""]  # fmt: skip

    titles = {
        "AB": "Table 8.1 — A and B (stage AB)",
        "D": "Table 8.2 — D (stage D)",
        "KL": "Table 8.3 — L, M and C (stage KL)",
        "Lab": "Table 8.4 — Lab (stage Lab)",
    }
    md += ["## Closed loop (Tables 8.1–8.4)", "",
           "Mean proxemic metric over test episodes ± 95 % confidence interval "
           "[episodes with any contact / episodes]. Learned rows fly with the learned path "
           "predictor and, in the stages with obstacles (KL, Lab), the collision override; "
           "the ablations drop the predictor or toggle the override, and the last row adds "
           "the braking safety filter (ours).", ""]  # fmt: skip
    for stage in POLICY_STAGES:
        types = STAGES[stage].eval_types
        sub = [s for s in summary if s.get("stage") == stage]
        if not sub:
            continue
        header, table = closed_loop_table(sub, types)
        png = figs / f"metric-{stage}.png"
        _bar_chart(png, sub, types, titles[stage])
        md += [f"### {titles[stage]}", "", markdown_table(header, table), "",
               f"![{stage}](figures/{png.name})", ""]  # fmt: skip

    md += ["## Learning (Tables 5.1, 5.2, 6.1–6.4)", ""]
    metrics = {k: v["metrics"] for k, v in learned.items()}
    for title, table in learning_tables(metrics):
        md += [f"### {title}", "", table, ""]
    md += ["### Training time", "", markdown_table(["model", "parameters", "epochs", "seconds"],
                                                  _training_rows(models_dir)), ""]  # fmt: skip
    try:
        from .figures import learning_figures
    except ImportError:  # pragma: no cover - the figures module ships with the package
        learning_figures = None
    if learning_figures is not None:
        for caption, png in learning_figures(
            figs, models_dir, out / "cache" / "datasets", out / "demos"
        ):
            md += [f"**{caption}**", "", f"![{caption}](figures/{png.name})", ""]

    dagger_rows = [
        [k[1], h["iteration"], h["beta"], h["labelled"], h["mean_metric"], h["contacts"]]
        for k, v in learned.items()
        for h in v.get("dagger", {}).get("history", [])
    ]
    if dagger_rows:
        md += ["## DAgger (beyond the thesis)", "",
               "The 3-layer policy flies the stage's train environments (the expert's share of "
               "the command is beta); the automatic expert labels every state it visits, and the "
               "policy is trained again on the demonstrations plus those states. The row "
               "`mlp3-dagger` of the closed-loop tables is the result.", "",
               markdown_table(["stage", "iteration", "beta", "labelled states",
                               "metric while flying", "contacts while flying"], dagger_rows),
               ""]  # fmt: skip
    md += ["## Demonstrations", "", markdown_table(*_demo_table(demo_stats)), ""]
    md += ["## Details per stage, type and controller", "", markdown_table(*_details(summary)), ""]

    md += ["## Trajectories", ""]
    for stage, specs in eval_specs.items():
        if not specs:
            continue
        ctrls = {
            n: c.build
            for n, c in stage_controllers(stage, str(models_dir), ablations=False).items()
        }
        shown = [n for n in ("expert", "mlp3-dagger", "mlp5") if n in ctrls]
        for name in shown:
            (ep,) = rollout([specs[0]], ctrls[name]())
            stem = f"{ep.env.meta.name}-{name}"
            png = figs / f"top-{stem}.png"
            top_down_png(ep, png)
            link = ""
            if settings.replays and name != "expert":
                page = out / "replays" / f"{stem}.html"
                replay_html(ep, page)
                save_episode(ep, out / "episodes" / f"{stem}.parquet")
                link = f" — [3-D replay](replays/{page.name})"
            md += [f"### {stem}{link}", "", f"![{stem}](figures/{png.name})", ""]

    timing_rows = [[k, v] for k, v in timings.items()]
    md += ["## Wall time per stage", "", markdown_table(["stage", "seconds"], timing_rows), ""]
    atomic_write_text(out / "REPORT.md", "\n".join(md))
    atomic_write_text(out / "index.html", _html(md))
    results = {"summary": summary, "episodes": rows, "demos": demo_stats,
               "learning": {f"{k[0]}-{k[1]}": v for k, v in learned.items()},
               "timings_s": timings}  # fmt: skip
    atomic_write_text(out / "results.json", json.dumps(results, default=float, indent=1))


def _html(md_lines: list[str]) -> str:
    """A plain HTML rendering of the report's Markdown (headings, tables, images, links)."""
    import re

    body: list[str] = []
    in_table = False
    for line in md_lines:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set(line) <= set("|-"):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                tag = "th"
            else:
                tag = "td"
            body.append(
                "<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>"
            )
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            text = html.escape(line.lstrip("# "))
            text = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', text)
            body.append(f"<h{level}>{text}</h{level}>")
        elif line.startswith("!["):
            m = re.match(r"!\[([^\]]*)\]\(([^)]+)\)", line)
            if m:
                body.append(f'<img alt="{html.escape(m[1])}" src="{html.escape(m[2])}">')
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    if in_table:
        body.append("</table>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 6px}"
             "img{max-width:100%}")  # fmt: skip
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>NASFM report</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>")  # fmt: skip
