"""The honest headline: ratio to the expert, its interval, the verdict, the choice on validation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from nasfm.evaluation.controllers import is_learned
from nasfm.pipeline.closed_loop import choose, row_slug
from nasfm.report.document import markdown_table, render_html
from nasfm.report.headline import ratio_interval, verdict
from nasfm.report.reproduce import model_label
from nasfm.report.thesis import thesis_ratio_to_expert


def test_thesis_ratios_are_the_3_layer_share_of_its_expert():
    r = thesis_ratio_to_expert()
    assert r["A"] == pytest.approx(0.7935 / 0.9236)
    expected = {"A": 0.86, "B": 0.69, "D": 0.95, "L": 0.77, "M": 0.66, "C": 0.85, "Lab": 0.79}
    assert {t: round(v, 2) for t, v in r.items()} == expected


def test_ratio_interval_of_a_constant_share_is_that_share():
    expert = np.array([0.8, 0.6, 0.9, 0.7])
    ratio, low, high = ratio_interval(0.5 * expert, expert)
    assert ratio == pytest.approx(0.5) and low == pytest.approx(0.5) and high == pytest.approx(0.5)


def test_ratio_interval_spreads_and_holds_the_ratio():
    expert = np.array([0.8, 0.8, 0.8, 0.8])
    ours = np.array([0.2, 0.8, 0.4, 0.6])
    ratio, low, high = ratio_interval(ours, expert)
    assert ratio == pytest.approx(0.625)
    assert 0.25 <= low < ratio < high <= 1.0
    one = ratio_interval(np.array([0.4]), np.array([0.8]))
    assert one[0] == 0.5 and math.isnan(one[1]) and math.isnan(one[2])


@pytest.mark.parametrize(
    ("low", "high", "expected"),
    [
        (0.9, 1.0, "reached"),
        (0.86, 0.9, "reached"),
        (0.5, 0.85, "short"),
        (0.8, 0.9, "not distinguishable"),
        (float("nan"), float("nan"), "not distinguishable"),
    ],
)
def test_verdict_respects_the_interval(low, high, expected):
    assert verdict(low, high, 0.86) == expected


def test_the_variant_is_chosen_by_success_then_metric_among_learned_rows():
    val = [
        {"env_type": "A", "controller": "expert", "success_rate": 1.0, "mean_metric": 0.9},
        {"env_type": "A", "controller": "mlp5", "success_rate": 0.5, "mean_metric": 0.8},
        {
            "env_type": "A",
            "controller": "mlp5 + safety filter",
            "success_rate": 1.0,
            "mean_metric": 0.6,
        },
        {"env_type": "A", "controller": "mlp3", "success_rate": 1.0, "mean_metric": 0.5},
        {"env_type": "B", "controller": "mlp3", "success_rate": 0.0, "mean_metric": 0.5},
        {"env_type": "B", "controller": "linear", "success_rate": 0.0, "mean_metric": 0.7},
    ]
    assert choose(val, is_learned) == {"A": "mlp5 + safety filter", "B": "linear"}


def test_names_and_tables():
    assert model_label("collision-collision-mlp2") == "collision-mlp2"
    assert model_label("policy-AB-mlp3-dagger") == "policy-AB-mlp3-dagger"
    assert row_slug("mlp3-dagger w/o collision override + safety filter") == (
        "mlp3-dagger-without-collision-override-safety-filter"
    )
    page = render_html(
        "**bold** `code`\n\n" + markdown_table(["a", "b"], [[1.5, "x|y"], [float("nan"), None]])
    )
    assert (
        page.count("<td>") == 4 and "<strong>bold</strong>" in page and "<code>code</code>" in page
    )
    assert "<td>x|y</td>" in page and "<td>–</td>" in page
    assert markdown_table(["a"], []) == "*(none in this run)*"
    assert "&lt;script&gt;" in render_html("<script>alert(1)</script>")  # raw HTML is escaped


def _summary_row(t, controller, metric, person, obstacle, braked=None):
    s = {"stage": "AB", "env_type": t, "controller": controller, "episodes": 2,
         "mean_metric": metric, "ci_low": metric, "ci_high": metric, "success_rate": 1.0,
         "episodes_with_contact": max(person, obstacle), "episodes_with_person": person,
         "episodes_with_obstacle": obstacle, "episodes_with_floor": 0,
         "episodes_with_bounds": 0}  # fmt: skip
    if braked is not None:
        s |= {"frac_braked": braked, "mean_braking": 0.25}
    return s


def _typed(results: dict) -> Any:
    """A results mapping as the report reads it: the typed results of a quick run."""
    from nasfm.report.results import Results

    info = {"quick": True, "seed": 0, "epochs": 1, "replays": 0, "conditions": "ideal"}
    return Results.model_validate({"settings": info, **results})


def test_the_headline_shows_ours_alone_and_over_the_filter_with_contacts_by_kind():
    from nasfm.report.headline import ALONE_KIND, FILTERED_KIND, headline, headline_rows

    summary = [
        _summary_row("A", "expert", 0.9, 0, 0),
        _summary_row("A", "mlp3", 0.6, 2, 1),
        _summary_row("A", "mlp3-dagger", 0.8, 1, 0),
        _summary_row("A", "mlp3-dagger + safety filter", 0.85, 0, 0, braked=0.125),
    ]
    episodes = [
        {"stage": "AB", "env_type": "A", "controller": r["controller"], "env_name": f"A-{i}",
         "mean_metric": r["mean_metric"]}
        for r in summary for i in range(2)
    ]  # fmt: skip
    by = {"alone": {"A": "mlp3-dagger"}, "filtered": {"A": "mlp3-dagger + safety filter"}}
    results = {"summary": summary, "validation": summary, "episodes": episodes,
               "chosen": {"AB": {"A": "mlp3-dagger + safety filter"}},
               "chosen_by": {"AB": by}}  # fmt: skip
    rows = headline_rows(_typed(results))
    assert [(r["kind"], r["row"]) for r in rows] == [
        ("thesis's method", "mlp3"),
        (ALONE_KIND, "mlp3-dagger"),
        (FILTERED_KIND, "mlp3-dagger + safety filter"),
    ]
    answer, section = headline(_typed(results))
    assert "touched something in 2 of its 2 test episodes (a person in 2)" in answer
    assert "touched something in 1 of 2 test episodes (a person in 1)" in answer
    line = next(x for x in section.splitlines() if "`mlp3-dagger + safety filter`" in x)
    assert "| 0 / 0 / 0 / 0 |" in line and "12.5 % · 0.250 m/s² |" in line
    line = next(x for x in section.splitlines() if "`mlp3`" in x)
    assert "| 2 / 1 / 0 / 0 |" in line and "| – |" in line
    # With the expert flown over the filter, the filtered row shows how often it braked it.
    results["summary"] = [*summary, _summary_row("A", "expert + safety filter", 0.9, 0, 0, 0.05)]
    _, section = headline(_typed(results))
    line = next(x for x in section.splitlines() if "`mlp3-dagger + safety filter`" in x)
    assert "12.5 % · 0.250 m/s² (expert 5.0 %) |" in line
    assert "expert + safety filter" not in [r["row"] for r in headline_rows(_typed(results))]
    # a variant taught among the type (beyond the thesis's protocol) gets a row of its own
    from nasfm.report.headline import AMONG_KIND

    among = "mlp3-wide-dagger-canopies"
    results["summary"].append(_summary_row("A", among, 0.88, 0, 0))
    results["episodes"] += [
        {
            "stage": "AB",
            "env_type": "A",
            "controller": among,
            "env_name": f"A-{i}",
            "mean_metric": 0.88,
        }
        for i in range(2)
    ]
    results["chosen_by"]["AB"]["among"] = {"A": among}
    assert [(r["kind"], r["row"]) for r in headline_rows(_typed(results))][3] == (AMONG_KIND, among)
    answer, _ = headline(_typed(results))
    assert "which the thesis keeps unseen (on A;" in answer
    assert answer.count("touched something in 0 of 2 test episodes") == 2  # filtered, among
    # a results file from before the two were told apart keeps its single "ours" row
    del results["chosen_by"]
    assert [r["kind"] for r in headline_rows(_typed(results))][1:] == ["ours (best variant)"]


def test_the_dagger_section_lists_every_variant_and_iteration_with_its_conditions():
    from nasfm.report.tables import dagger_section

    def h(i, cond):
        return {"iteration": i, "beta": 0.5 if i == 1 else 0.0, "noise": 0.0, "labelled": 10,
                "mean_metric": 0.9, "contacts": 2 - i, "conditions": cond}  # fmt: skip

    metrics = {"train": {"skill": 0.71}, "val": {"skill": 0.42}}
    learned = {
        "policy-KL": {"dagger": {"variant": "mlp3-dagger",
                                 "history": [h(1, "ideal"), h(2, "ideal")]},
                      "dagger_robust": {"variant": "mlp3-dagger-robust",
                                        "history": [h(1, "quadrotor + mocap + gusts")]},
                      "dagger_wide": {"variant": "mlp3-wide-dagger-dart",
                                      "history": [h(1, "ideal")], "metrics": metrics,
                                      "samples": {"train": 1234},
                                      "file": "m/policy-KL-mlp3-wide-dagger-dart.npz"}},
        "predictor-paths": {"files": {}},
    }  # fmt: skip
    learned["policy-KL"]["mlp3-wide-dagger-canopies"] = {
        "variant": "mlp3-wide-dagger-canopies",
        "history": [h(1, "ideal")],
    }
    md = "\n".join(dagger_section(learned))
    assert "| KL | mlp3-wide-dagger-canopies | 1 | ideal | 0.500 |" in md
    assert "`mlp3-wide-dagger-canopies` (beyond the thesis's protocol)" in md
    assert "| KL | mlp3-dagger | 2 | ideal | 0.000 |" in md
    assert "| KL | mlp3-dagger-robust | 1 | quadrotor + mocap + gusts | 0.500 |" in md
    # the wide run is named by its output; its fit: aggregate size, both skills, last contacts
    assert "| KL | mlp3-wide-dagger-dart | 1 | ideal | 0.500 |" in md
    assert "| KL | mlp3-wide-dagger-dart | 1234 | 0.710 | 0.420 | 1 |" in md
    assert dagger_section({"policy-KL": {"files": {}}}) == []


def test_results_round_trip_and_a_file_of_another_version_is_refused_in_one_line(tmp_path):
    import json

    from nasfm.report.results import ResultsError, load_results, save_results

    results = _typed({"summary": [{"stage": "AB", "mean_metric": float("nan")}],
                      "timings_s": {"demos": 1.5}})  # fmt: skip
    path = save_results(results, tmp_path / "results.json")
    back = load_results(path)
    assert back.timings_s == {"demos": 1.5} and math.isnan(back.summary[0]["mean_metric"])
    assert back.settings == results.settings
    data = json.loads(path.read_text())
    for change, field in ((("version", 0), "format/version"), (("format", "x"), "format/version"),
                          (("settings", {"quick": True}), "settings.seed")):  # fmt: skip
        bad = tmp_path / f"bad-{change[0]}.json"
        bad.write_text(json.dumps({**data, change[0]: change[1]}))
        with pytest.raises(ResultsError) as err:
            load_results(bad)
        message = str(err.value)
        assert message.startswith(f"{bad}: {field}") and "\n" not in message
    (tmp_path / "cut.json").write_text(path.read_text()[:40])
    with pytest.raises(ResultsError, match="cut.json: not a results file"):
        load_results(tmp_path / "cut.json")
