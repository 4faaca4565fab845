"""The AR.Drone velocity-command model (nasfm.sim.flight.ardrone)."""

from __future__ import annotations

import numpy as np
import pytest

from nasfm.sim.flight import FLIGHT_MODELS, ARDroneFlight, ARDroneParams, ARDroneState, FlightModel
from nasfm.sim.flight.ardrone import PLAN_RATE_ARDRONE, RISE_TIME_ARDRONE
from nasfm.sim.flight.bench import bench_model
from nasfm.sim.flight.vehicles import ARDRONE

DT = 1.0 / 30.0


def test_registered():
    assert FLIGHT_MODELS["ardrone"] is ARDroneFlight
    assert ARDroneFlight().substeps(DT) == 8


def test_velocity_command_integrates_the_acceleration():
    """v_cmd += a dt each step, a clipped to a_max, as the thesis's ROS node did."""
    m = ARDroneFlight()
    st = m.initial(np.zeros((1, 3)) + [0, 0, 1.5], np.zeros((1, 3)))
    assert isinstance(st, ARDroneState)
    a = np.array([[0.6, -0.3, 0.15]])
    for k in range(1, 11):
        st = m.integrate(st, a, DT, np.ones(1, bool))
        np.testing.assert_allclose(st.v_cmd[0], a[0] * k * DT, rtol=1e-12)
    st = m.integrate(st, np.array([[100.0, 0.0, 0.0]]), DT, np.ones(1, bool))
    assert st.v_cmd[0, 0] == pytest.approx(0.6 * 10 * DT + ARDRONE.a_max * DT)


def test_limits_hold():
    """Commanded speeds, climb rate and tilt never pass the vehicle's limits."""
    m = ARDroneFlight()
    p = m.params
    B = 3
    st = m.initial(np.zeros((B, 3)) + [0, 0, 2.0], np.zeros((B, 3)))
    cmd = np.array([[3.0, 3.0, 3.0], [-3.0, 1.0, -3.0], [0.0, -3.0, 3.0]])
    for _ in range(150):
        st = m.integrate(st, cmd, DT, np.ones(B, bool))
        assert (np.hypot(st.v_cmd[:, 0], st.v_cmd[:, 1]) <= p.v_max + 1e-12).all()
        assert (np.abs(st.v_cmd[:, 2]) <= p.vz_max + 1e-12).all()
        assert (np.abs(st.tilt) <= p.tilt_max + 1e-12).all()
        assert (np.abs(st.vel[:, 2]) <= p.vz_max + 1e-9).all()
        assert (st.pos[:, 2] >= 0.0).all()
    # the horizontal speed settles at the limit, less the drag's steady error
    speed = np.hypot(st.vel[:, 0], st.vel[:, 1])
    assert (speed < p.v_max + 0.01).all() and (speed > 0.9 * p.v_max).all()


@pytest.mark.parametrize(("axis", "documented"), [(0, RISE_TIME_ARDRONE), (2, ARDRONE.tau_vz)])
def test_documented_time_constant(axis, documented):
    """A step of the velocity command is followed in the documented time (63 %), drag 0."""
    m = ARDroneFlight(ARDroneParams(drag=0.0))
    h = 1.0 / 240.0
    st = m.initial(np.zeros((1, 3)) + [0, 0, 2.0], np.zeros((1, 3)))
    v_cmd = np.zeros((1, 3))
    v_cmd[0, axis] = 0.5
    st = st.replace(v_cmd=v_cmd)
    v = []
    for _ in range(480):
        st = m.integrate(st, np.zeros((1, 3)), h, np.ones(1, bool))
        v.append(st.vel[0, axis] / 0.5)
    v = np.array(v)
    t63 = (np.argmax(v >= 0.632) + 1) * h
    assert abs(t63 - documented) < 0.02, t63
    assert abs(v[-1] - 1.0) < 0.01
    assert v.max() < 1.02  # sluggish, hardly any overshoot


def test_pure_deterministic_batch_equals_single_inactive_unchanged():
    m = ARDroneFlight()
    B = 7
    rng = np.random.default_rng(3)
    st = m.initial(rng.normal(size=(B, 3)) + [0, 0, 2], rng.normal(size=(B, 3)))
    for _ in range(3):
        st = m.integrate(st, rng.normal(size=(B, 3)) * 2, DT, np.ones(B, bool))
    cmd = rng.normal(size=(B, 3)) * 2
    wind = rng.normal(size=(B, 3))
    active = np.array([1, 0, 1, 1, 0, 1, 1], bool)
    before = {k: v.copy() for k, v in vars(st).items()}
    cmd0 = cmd.copy()
    a = m.integrate(st, cmd, DT, active, wind)
    b = m.integrate(st, cmd, DT, active, wind)
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(st, k), v)
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(cmd, cmd0)
    for i in range(B):
        one = m.integrate(st.take(i), cmd[i : i + 1], DT, active[i : i + 1], wind[i : i + 1])
        for k in before:
            np.testing.assert_array_equal(getattr(one, k)[0], getattr(a, k)[i])
        if not active[i]:
            for k in before:
                np.testing.assert_array_equal(getattr(a, k)[i], getattr(st, k)[i])
    np.testing.assert_allclose(a.acc[active], (a.vel[active] - st.vel[active]) / DT)


def test_initial_is_trimmed():
    """Started at a velocity with the command equal to it, the drone keeps flying at it."""
    m = ARDroneFlight()
    st = m.initial(np.zeros((1, 3)) + [0, 0, 2], np.array([[1.0, 0.5, 0.0]]))
    for _ in range(30):
        st = m.integrate(st, np.zeros((1, 3)), DT, np.ones(1, bool))
    np.testing.assert_allclose(st.vel[0], [1.0, 0.5, 0.0], atol=0.05)


def test_benchmark_runs():
    """The benchmark function returns figures (timings are printed, never asserted)."""
    wall, cpu = bench_model(ARDroneFlight(), 4, seconds=0.01)
    assert wall > 0 and cpu > 0


def test_the_fused_plan_flies_the_same_numbers_as_integrate():
    """ARDroneFlight.fly_plan (one kernel, still air) at the simulator's own sub-step rate
    equals the generic loop over integrate."""
    rng = np.random.default_rng(5)
    M, K = 41, 5
    model = ARDroneFlight(plan_rate=240.0)
    state = model.initial(rng.normal(size=(M, 3)) + [0, 0, 2], rng.normal(size=(M, 3)))
    plans = rng.normal(size=(M, K, 3)) * 4.0  # beyond a_max: the clip is exercised
    hold = rng.normal(size=(M, 3))
    fused = model.fly_plan(state, plans, hold, 0.9, 3, 1 / 30)
    generic = FlightModel.fly_plan(model, state, plans, hold, 0.9, 3, 1 / 30)
    assert fused.shape == (M, K, 3)
    np.testing.assert_allclose(fused, generic, rtol=0, atol=1e-12)
    assert np.abs(np.diff(fused, axis=1)).max() > 0.01  # the plans move the drones


def test_the_planning_rate_flies_close_to_the_simulators():
    """The plans at PLAN_RATE_ARDRONE (the expert's) end within a few centimetres of the same
    plans at the simulator's 240 Hz over a 2-s horizon, and a coarser rate cuts the sub-steps."""
    rng = np.random.default_rng(8)
    M, K = 64, 20
    coarse, fine = ARDroneFlight(), ARDroneFlight(plan_rate=240.0)
    assert coarse.plan_rate == PLAN_RATE_ARDRONE < coarse.sub_rate
    state = fine.initial(rng.normal(size=(M, 3)) + [0, 0, 2], rng.normal(size=(M, 3)))
    plans = rng.normal(size=(M, K, 3)) * 2.0
    hold = rng.normal(size=(M, 3))
    a = coarse.fly_plan(state, plans, hold, 0.6, 3, 1 / 30)
    b = fine.fly_plan(state, plans, hold, 0.6, 3, 1 / 30)
    gap = np.linalg.norm(a - b, axis=2)
    assert 0.0 < gap.max() < 0.1  # m, after 2 s of flight that moves them metres
    assert np.linalg.norm(b[:, -1] - state.pos, axis=1).mean() > 1.0


@pytest.mark.parametrize("rate", [0.0, -1.0, 480.0])
def test_a_planning_rate_out_of_range_is_refused(rate):
    with pytest.raises(ValueError, match="plan_rate"):
        ARDroneFlight(plan_rate=rate)
