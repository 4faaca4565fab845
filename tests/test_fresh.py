"""Fresh environments: past every split, and contact rates with their exact intervals."""

from __future__ import annotations

import math

import pytest

from nasfm.evaluation.evaluate import rate_interval
from nasfm.pipeline.fresh import headline_row_types
from nasfm.pipeline.learning import ALSO_START
from nasfm.world.splits import FRESH_START, SPLITS, fresh_indices

Z = 1.959963984540054  # the two-sided 95 % normal quantile


def test_fresh_environments_lie_past_every_split_and_every_learning_environment():
    assert fresh_indices(3) == [FRESH_START, FRESH_START + 1, FRESH_START + 2]
    # DAgger's fresh environments of a type count up from its split by at most a few hundred
    # per iteration, its taught-among ones from ALSO_START: both far below
    assert 100 * (ALSO_START + max(s.count for s in SPLITS.values())) < FRESH_START
    with pytest.raises(ValueError, match="not a count"):
        fresh_indices(-1)


def test_the_rate_interval_is_wilsons():
    # no event in n: the Wilson interval is [0, z² / (n + z²)] exactly
    for n in (10, 100):
        low, high = rate_interval(0, n)
        assert low == 0.0 and high == pytest.approx(Z**2 / (n + Z**2), rel=1e-12)
    # k events: centre (k + z²/2) / (n + z²), half width z sqrt(k(n-k)/n + z²/4) / (n + z²)
    k, n = 15, 100
    centre = (k + Z**2 / 2) / (n + Z**2)
    half = Z * math.sqrt(k * (n - k) / n + Z**2 / 4) / (n + Z**2)
    assert rate_interval(k, n) == pytest.approx((centre - half, centre + half), rel=1e-12)
    assert all(math.isnan(v) for v in rate_interval(0, 0))


def test_each_headline_row_flies_the_types_it_stands_on():
    rows = {"expert": 0, "mlp3": 0, "mlp3-dagger": 0, "mlp3-dagger + safety filter": 0,
            "mlp5": 0}  # fmt: skip
    chosen_by = {"alone": {"K": "mlp3-dagger", "L": "mlp3"},
                 "filtered": {"K": "mlp3-dagger + safety filter"}}  # fmt: skip
    got = headline_row_types(chosen_by, ("K", "L"), rows)
    assert got == {"expert": ["K", "L"], "mlp3": ["K", "L"], "mlp3-dagger": ["K"],
                   "mlp3-dagger + safety filter": ["K"]}  # fmt: skip


def test_the_fresh_rows_fly_fresh_environments_through_the_runner(tmp_path, monkeypatch):
    import nasfm.pipeline.fresh as fresh
    from nasfm.evaluation.controllers import parse_controller
    from nasfm.pipeline.runner import Runner

    monkeypatch.setattr(fresh, "POLICY_STAGES", ("Lab",))
    cheap = {n: parse_controller(n) for n in ("asfm", "follow")}  # the expert takes longer
    monkeypatch.setattr(fresh, "stage_controllers", lambda stage, folder: cheap)
    chosen_by = {"Lab": {"alone": {"Lab": "asfm"}}}
    runner = Runner(tmp_path / "cache", 1, lambda _m: None)
    rows = fresh.fresh_rows(0, 1, tmp_path, chosen_by, {}, runner)
    assert [(r["controller"], r["part"], r["stage"]) for r in rows] == [("asfm", "fresh", "Lab")]
    assert [r["env_name"] for r in rows] == [f"Lab-{i:04d}" for i in fresh_indices(1)]
    assert fresh.fresh_rows(0, 0, tmp_path, chosen_by, {}, runner) == []
