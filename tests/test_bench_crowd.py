"""The people part of ``nasfm bench sim`` (its figures are not asserted: benchmarks report)."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

import nasfm.bench.sim as bench
from nasfm.bench.sim import CROWD_DENSITY, PEOPLE_PATHS, bench_people, crowd_beside, mixed_env
from nasfm.cli import app
from nasfm.config import PeopleParams


def test_the_crowd_is_added_beside_the_environment_at_its_density():
    rng = np.random.default_rng(0)
    for i in range(8):
        spec = mixed_env(i)
        out = crowd_beside(spec, 20, rng)
        assert out.bounds is None and len(out.bots) == len(spec.bots) + 20
        assert out.bots[: len(spec.bots)] == spec.bots
        assert (out.walls, out.trunks, out.canopies) == (spec.walls, spec.trunks, spec.canopies)
        xy = np.array([b.start for b in out.bots[len(spec.bots) :]])
        side = (20 / CROWD_DENSITY) ** 0.5
        reach = [t.center[0] + t.radius for t in spec.trunks] + [spec.companion.position[0]]
        assert xy[:, 0].min() >= max(reach) + 10.0
        assert np.ptp(xy, axis=0).max() <= side


def test_bench_people_times_every_path_for_every_size():
    rows = bench_people(batch=3, sizes=(0, 4), steps=2, repeat=1)
    assert [r["bots"] for r in rows] == [0, 4]
    for r in rows:
        assert set(r["env_steps_per_s"]) == set(PEOPLE_PATHS)
        assert min(r["env_steps_per_s"].values()) > 0
        assert r["over_before"] == r["env_steps_per_s"]["auto"] / r["env_steps_per_s"]["before"]
    assert PEOPLE_PATHS["before"].person_cutoff > 100.0  # as good as none
    assert PEOPLE_PATHS["auto"] == PeopleParams()


def test_bench_sim_people_only_prints_the_table(monkeypatch):
    monkeypatch.setattr(bench, "CROWD_SIZES", (0, 2))
    out = CliRunner().invoke(app, ["bench", "sim", "--people-only", "--batch", "2"])
    assert out.exit_code == 0, out.output
    assert "default/before" in out.output
    lines = [ln.split() for ln in out.output.splitlines() if ln.strip()[:1].isdigit()]
    assert [ln[0] for ln in lines] == ["0", "2"] and all(ln[-1].endswith("x") for ln in lines)
