"""The on-board sensing benchmark's machinery (its figures are not asserted: benchmarks report)."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from nasfm.bench.range import _mixed, _Sensing, bench_range
from nasfm.cli import app
from nasfm.sim.engine import step
from nasfm.sim.range_sensor import RangeSensorParams

SMALL = RangeSensorParams(h_rays=16, v_rays=2)


def test_bench_range_gives_every_row():
    r = bench_range(batch=8, steps=3, repeat=1, sensor=SMALL)
    assert r["rays_per_s"] > 0 and r["rays_per_s_exact"] > 0 and r["rays_per_scan"] == 32
    rows = {(row["loop"], row["sensing"]): row for row in r["steps"]}
    sensing = ("no sensing", "range sensor", "range sensor + people", "sensed world")
    assert set(rows) == {(loop, s) for loop in ("step", "asfm") for s in sensing}
    for loop in ("step", "asfm"):
        assert rows[(loop, "no sensing")]["over_no_sensing"] == 1.0
    assert all(row["env_steps_per_s"] > 0 for row in rows.values())


def test_the_sensing_loop_scans_at_its_rate_and_tracks_people():
    world = _mixed(8)
    sensing = _Sensing(SMALL, people=True)
    taken = []
    for _ in range(7):
        sensing(world)
        taken.append(sensing.scan.step.copy())
        world = step(world, np.zeros((8, 3)))
    np.testing.assert_array_equal(np.array(taken)[:, 0], [0, 0, 0, 3, 3, 3, 6])  # 10 Hz
    assert sensing.tracks.alive.any()


def test_cli_refuses_a_bad_sensor_in_one_line():
    for args, field in (
        (["--h-rays", "1000", "--v-rays", "1000"], "rays"),
        (["--rate", "0"], "rate"),
    ):
        r = CliRunner().invoke(app, ["bench", "range", *args])
        assert r.exit_code == 1
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and "nasfm bench range" in lines[0] and field in lines[0]
