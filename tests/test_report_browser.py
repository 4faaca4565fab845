"""The report read as a user reads it: ``index.html`` and two replay pages in headless Chromium.

The report is written by :func:`nasfm.report.reproduce.write_report` from a small
``results.json`` of hand-built episodes (no pipeline run), then opened in Debian's
``chromium`` driven by Playwright: every table has body cells, Markdown is rendered
(no literal ``**`` or ``---``), the page logs no console error (nor a warning of
plotly's, such as ``Invalid color specifier``) and requests nothing
outside ``file://``, and each replay page draws a plotly 3-D scene; the page of an episode
that carries a sensed layer draws it and its button hides it.

``python tests/test_report_browser.py REPORT_DIR`` prints the same findings for any
report folder.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from nasfm.episodes.store import save_episode
from nasfm.evaluation.controllers import is_filtered, is_learned
from nasfm.evaluation.evaluate import episode_rows, summarise
from nasfm.pipeline.closed_loop import choose, row_slug
from nasfm.pipeline.reproduce import summarise_by_stage
from nasfm.report.replay_sensed import HITS_NAME, TOGGLE_LABELS
from nasfm.report.reproduce import write_report
from nasfm.sim.episode import Ragged, SensedLayer
from nasfm.sim.state import Outcome
from test_store import make_episode  # the hand-built episode of the store tests

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",  # a container's /dev/shm can be a few MB
]
#: Patience per page on a busy 2-core machine (a replay page embeds 4.6 MB of plotly.js).
TIMEOUT_MS = 180_000
#: Schemes that never leave the machine.
LOCAL = ("file:", "data:", "about:", "blob:")

# (stage, type) -> environments; controller -> lateral shift of the drone (m)
TYPES = {("AB", "A"): 2, ("AB", "B"): 2, ("D", "D"): 2}
CONTROLLERS = {"expert": 0.0, "mlp3": 0.3, "mlp5": 0.6, "mlp5 + safety filter": 0.1}
#: The showcase episodes (each gets a top-down figure and a replay page).
SHOWN = {("A-0000", "mlp5"), ("D-0000", "mlp3")}
#: The showcase episode that carries a sensed layer (what the drone sensed on board).
SENSED = ("D-0000", "mlp3")


def _sensed_layer(ep: Any) -> SensedLayer:
    """A hand-built layer: a scan every 15 frames of points on a wall at y = 3 m, the bots
    detected and tracked where they are."""
    T = ep.frames
    scanned = np.arange(T) % 15 == 0
    wall = np.column_stack([np.linspace(0.0, 6.0, 40), np.full(40, 3.0), np.full(40, 1.0)])
    hits = [wall + [0.05 * t, 0.0, 0.0] if scanned[t] else np.empty((0, 3)) for t in range(T)]
    bots = [ep.people_pos[t, 1:] for t in range(T)]
    return SensedLayer(scanned, Ragged.of(hits, 3), Ragged.of(bots, 2), Ragged.of(bots, 2))


def _episodes() -> list[tuple[str, str, str, str, Any]]:
    """(stage, type, env name, controller, episode) of the small report."""
    base = make_episode(frames=90)
    out = []
    for (stage, t), n in TYPES.items():
        for i in range(n):
            for c, shift in CONTROLLERS.items():
                pos = base.drone_pos + [0.0, shift + 0.1 * i, 0.0]
                contact = base.contact if c == "mlp5" else np.zeros_like(base.contact)
                ep = dataclasses.replace(
                    base, drone_pos=pos, contact=contact, controller=c, outcome=Outcome.REACHED
                )
                if (f"{t}-{i:04d}", c) == SENSED:
                    ep = dataclasses.replace(ep, sensed=_sensed_layer(ep))
                out.append((stage, t, f"{t}-{i:04d}", c, ep))
    return out


def build_small_report(out: Path) -> Path:
    """Write ``results.json`` of hand-built episodes into ``out`` and the report from it."""
    rows, showcase = [], []
    for stage, t, env, c, ep in _episodes():
        (row,) = episode_rows([ep], c)
        rows.append(row | {"stage": stage, "env_type": t, "env_name": env})
        if (env, c) in SHOWN:
            path = out / "episodes" / f"{env}-{row_slug(c)}.parquet"
            save_episode(ep, path)
            showcase.append({"stage": stage, "row": c, "env": env, "file": str(path)})
    summary = summarise_by_stage(rows, summarise)
    chosen: dict[str, dict[str, str]] = {}
    chosen_by: dict[str, dict[str, dict[str, str]]] = {}
    for stage in {s["stage"] for s in summary}:
        sub = [s for s in summary if s["stage"] == stage]
        chosen[stage] = choose(sub, is_learned)
        chosen_by[stage] = {
            "alone": choose(sub, lambda r: is_learned(r) and not is_filtered(r)),
            "filtered": choose(sub, lambda r: is_learned(r) and is_filtered(r)),
        }
    results = {
        "format": "nasfm.results",
        "version": 1,
        "settings": {"quick": True, "seed": 0, "epochs": 3, "replays": 1, "conditions": "ideal"},
        "summary": summary,
        "validation": summary,
        "chosen": chosen,
        "chosen_by": chosen_by,
        "showcase": showcase,
        "test_envs": {"AB": ["A-0000"], "D": ["D-0000"]},
        "episodes": rows,
        "demos": [],
        "learning": {},
        "timings_s": {"evaluate": 1.0},
    }
    (out / "results.json").write_text(json.dumps(results, default=float))
    write_report(out)
    return out


def read_in_browser(report: Path) -> dict[str, Any]:
    """What Chromium finds in ``report/index.html`` and every replay page it links."""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            return _read(browser, report)
        finally:
            browser.close()


def _problem(message: Any) -> bool:
    """A console error, or a warning of plotly's own (it logs them with ``console.trace``)."""
    return message.type == "error" or message.text.startswith(("WARN:", "ERROR:"))


def _open(browser: Any, path: Path) -> tuple[Any, dict[str, list[str]]]:
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    seen: dict[str, list[str]] = {"errors": [], "requests": []}
    page.on("console", lambda m: seen["errors"].append(m.text) if _problem(m) else None)
    page.on("pageerror", lambda e: seen["errors"].append(str(e)))
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.goto(path.resolve().as_uri(), wait_until="load")
    return page, seen


def _read(browser: Any, report: Path) -> dict[str, Any]:
    page, seen = _open(browser, report / "index.html")
    tables = page.eval_on_selector_all(
        "table", "ts => ts.map(t => t.querySelectorAll('tbody td').length)"
    )
    found: dict[str, Any] = {
        "tables": len(tables),
        "tables_without_body_cells": sum(1 for n in tables if n == 0),
        "td": sum(tables),
        "tr": page.eval_on_selector_all("tr", "rs => rs.length"),
        "strong": page.eval_on_selector_all("strong", "xs => xs.length"),
        "code": page.eval_on_selector_all("code", "xs => xs.length"),
        "literal_markdown": [m for m in ("**", "| ---", "|---") if m in page.inner_text("body")],
        "images_broken": page.eval_on_selector_all(
            "img", "xs => xs.filter(i => !(i.complete && i.naturalWidth > 0)).length"
        ),
        "replay_links": page.eval_on_selector_all("a[href^='replays/']", "xs => xs.length"),
        "console_errors": seen["errors"],
        "remote_requests": [u for u in seen["requests"] if not u.startswith(LOCAL)],
        "replays": [],
    }
    hrefs = page.eval_on_selector_all("a[href^='replays/']", "xs => xs.map(a => a.href)")
    page.close()
    for href in hrefs:
        replay, seen = _open(browser, Path(href.removeprefix("file://")))
        replay.wait_for_selector(".js-plotly-plot .gl-container canvas")
        replay.wait_for_timeout(2000)  # plotly's warnings come while the scene settles
        names = replay.evaluate(
            "() => document.querySelector('.js-plotly-plot').data.map(d => d.name)"
        )
        hidden = None
        if HITS_NAME in names:  # the sensed layer's button hides its traces
            replay.click(f"text={TOGGLE_LABELS[1]}")
            replay.wait_for_timeout(500)
            hidden = replay.evaluate(
                "() => document.querySelector('.js-plotly-plot').data"
                ".filter(d => d.legendgroup === 'sensed').map(d => d.visible)"
            )
        found["replays"].append(
            {
                "page": href.rsplit("/", 1)[-1],
                "scene": replay.evaluate(
                    "() => !!document.querySelector('.js-plotly-plot')._fullLayout.scene"
                ),
                "traces": replay.evaluate(
                    "() => document.querySelector('.js-plotly-plot').data.length"
                ),
                "title": replay.evaluate(
                    "() => document.querySelector('.js-plotly-plot').layout.title.text"
                ),
                "names": names,
                "sensed_hidden": hidden,
                "console_errors": seen["errors"],
                "remote_requests": [u for u in seen["requests"] if not u.startswith(LOCAL)],
            }
        )
        replay.close()
    return found


@pytest.fixture(scope="module")
def found(tmp_path_factory) -> dict[str, Any]:
    return read_in_browser(build_small_report(tmp_path_factory.mktemp("report")))


def test_every_table_has_body_cells_and_markdown_renders(found):
    assert found["tables"] >= 6  # headline, 8.1, 8.2, social, demos, details, timings
    assert found["tables_without_body_cells"] == 0
    assert found["strong"] > 0 and found["code"] > 0
    assert found["literal_markdown"] == []
    assert found["images_broken"] == 0


def test_page_logs_no_error_and_stays_on_the_machine(found):
    assert found["console_errors"] == []
    assert found["remote_requests"] == []


def test_two_replay_pages_draw_a_scene_without_errors(found):
    assert len(found["replays"]) == 2  # one per stage
    for r in found["replays"]:
        assert r["scene"] and r["traces"] >= 8, r
        assert r["console_errors"] == [], r
        assert r["remote_requests"] == [], r


def test_the_sensed_episodes_page_draws_the_layer_and_its_button_hides_it(found):
    with_layer = [r for r in found["replays"] if HITS_NAME in r["names"]]
    assert len(with_layer) == 1 and " · mlp3 · " in with_layer[0]["title"], found["replays"]
    assert with_layer[0]["sensed_hidden"] == [False, False, False]


def test_replay_titles_carry_the_row_name_and_contacts(found):
    titles = [r["title"] for r in found["replays"]]
    assert any(" · mlp5 · " in t and "contacts (" in t for t in titles), titles


def test_headline_and_glossary_are_in_the_report(tmp_path_factory):
    out = build_small_report(tmp_path_factory.mktemp("md"))
    md = (out / "REPORT.md").read_text()
    assert md.index("Does the learned drone") < md.index("## The headline")
    for phrase in (
        "Verdict rule",
        "thesis's method",
        "ours alone (no safety filter)",
        "ours + safety filter",
        "person / obstacle / floor / bounds",
        "## Glossary",
        "ratio to our expert",
        "d_A, d_B, d_C",
    ):
        assert phrase in md, phrase
    assert "collision-collision" not in md


if __name__ == "__main__":  # findings for any report folder
    print(json.dumps(read_in_browser(Path(sys.argv[1])), indent=1))
