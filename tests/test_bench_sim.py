"""The simulator benchmark's machinery (its figures are not asserted: benchmarks report)."""

from __future__ import annotations

import dataclasses

import numpy as np

from nasfm.bench.sim import _restart, steps_per_second
from nasfm.sim.engine import step
from nasfm.sim.flight import QuadrotorFlight
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate


def test_restart_sets_back_only_the_ended_environments_flight_state_included():
    flight = QuadrotorFlight()
    start = from_specs([generate(t, 0, 0) for t in ("A", "C", "Lab")], flight=flight)
    world = start
    for _ in range(5):
        world = step(world, np.full((3, 3), 0.5), flight=flight)
    done = np.array([True, False, True])
    back = _restart(world.state, start.state, done)
    names = [f.name for f in dataclasses.fields(world.state.drone)]
    assert len(names) > 3  # the quadrotor's attitude, rates, rotor speeds too
    for name in names:
        got, old, cur = (getattr(s.drone, name) for s in (back, start.state, world.state))
        np.testing.assert_array_equal(got[done], old[done])
        np.testing.assert_array_equal(got[~done], cur[~done])
    np.testing.assert_array_equal(back.step, [0, 5, 0])
    np.testing.assert_array_equal(back.people_pos[1], world.state.people_pos[1])


def test_steps_per_second_runs_every_flight_model_and_gives_a_rate():
    specs = [generate("A", i, 0) for i in range(4)]
    assert steps_per_second(specs, steps=3, repeat=1) > 0
    assert steps_per_second(specs, steps=3, repeat=1, flight=QuadrotorFlight()) > 0


def test_bench_flight_prints_every_flight_model_and_refuses_bad_batches():
    from typer.testing import CliRunner

    from nasfm.cli import app

    runner = CliRunner()
    out = runner.invoke(app, ["bench", "flight", "--seconds", "0.02", "--batches", "2",
                              "--no-rotorpy"])  # fmt: skip
    assert out.exit_code == 0, out.output
    for name in ("quadrotor (midpoint, 240 Hz)", "quadrotor (rk4, 240 Hz)", "ardrone (240 Hz)"):
        assert f"{name}" in out.output and "B=    2" in out.output
    bad = runner.invoke(app, ["bench", "flight", "--batches", "2,x"])
    assert bad.exit_code != 0 and "positive whole numbers" in bad.output
