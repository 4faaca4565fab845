"""The honest headline: ratio to the expert, its interval, the verdict, the choice on validation."""

from __future__ import annotations

import math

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
