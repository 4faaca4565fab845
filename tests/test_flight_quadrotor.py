"""The rigid-body quadrotor (nasfm.sim.flight.quadrotor) and its vehicle parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nasfm.sim.flight import FLIGHT_MODELS, QuadrotorFlight, QuadrotorParams, QuadrotorState
from nasfm.sim.flight.quadrotor import RISE_TIME_CRAZYFLIE
from nasfm.sim.flight.vehicles import CRAZYFLIE, ARDroneParams, VehicleFileError

DT = 1.0 / 30.0


def _tilt(quat: np.ndarray) -> np.ndarray:
    """Angle between body z and world z, rad, of (B, 4) quaternions [x, y, z, w]."""
    return np.arccos(np.clip(1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2), -1.0, 1.0))


def _commands(T: int, B: int = 1, seed: int = 0) -> np.ndarray:
    """(T, B, 3) varied acceleration setpoints within ±2.5 m/s², m/s²."""
    t = np.arange(T)[:, None] * DT
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, size=(1, B, 3))
    freq = np.array([1.3, 0.9, 2.1])
    c = np.stack([1.5, 1.0, 0.8])[None, None] * np.sin(freq * t[:, :, None] + phase)
    c[T // 3 : T // 3 + 12] += np.array([1.0, -1.0, 0.5])
    return c


def _fly(model, state, cmds, active=None, wind=None):
    B = state.batch_size
    active = np.ones(B, bool) if active is None else active
    traj = [state]
    for c in cmds:
        state = model.integrate(state, c, DT, active, wind)
        traj.append(state)
    return traj


def test_registered_and_substeps():
    assert FLIGHT_MODELS["quadrotor"] is QuadrotorFlight
    m = QuadrotorFlight()
    assert m.substeps(DT) == 8  # 240 Hz
    assert QuadrotorFlight(sub_rate=200).substeps(DT) == 7  # >= 200 Hz
    with pytest.raises(ValueError, match="200 Hz"):
        QuadrotorFlight(sub_rate=100)


T_ROTORPY = 60  # control steps: 2 s


@pytest.fixture(scope="module")
def rotorpy_reference():
    """RotorPy's trajectory (positions, velocities: (T+1, 3)) for :func:`_commands`."""
    pytest.importorskip("rotorpy")
    from rotorpy.vehicles.crazyflie_params import quad_params  # optional dependency (dev)
    from rotorpy.vehicles.multirotor import Multirotor  # optional dependency (dev)

    cmds = _commands(T_ROTORPY)
    s = {
        "x": np.zeros(3),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(4, CRAZYFLIE.hover_rotor_speed),
    }
    vehicle = Multirotor(
        quad_params,
        initial_state={k: v.copy() for k, v in s.items()},
        control_abstraction="cmd_acc",
        aero=True,
        integrator_kwargs={"method": "RK45", "rtol": 1e-9, "atol": 1e-11},
    )
    n_sub = QuadrotorFlight().substeps(DT)
    pos, vel = [s["x"].copy()], [s["v"].copy()]
    for c in cmds[:, 0]:
        for _ in range(n_sub):
            s = vehicle.step(s, {"cmd_acc": c + np.array([0.0, 0.0, 9.81])}, DT / n_sub)
        pos.append(s["x"].copy())
        vel.append(s["v"].copy())
    return np.array(pos), np.array(vel)


@pytest.mark.parametrize(("integrator", "tol"), [("midpoint", 1e-3), ("rk4", 1e-6)])
def test_matches_rotorpy(rotorpy_reference, integrator, tol):
    """Same vehicle, same commands: our trajectory equals RotorPy's Multirotor (cmd_acc).

    RotorPy 3.0.0 with ``crazyflie_params``, ``aero=True``, ``control_abstraction='cmd_acc'``
    (command: the mass-normalised thrust vector, i.e. our acceleration plus g e_z), stepped
    at 240 Hz with the command held over each 1/30 s control step — the same zero-order
    hold of the rotor setpoints as our sub-steps — and integrated by RK45 to rtol 1e-9
    (a reference solution). Our autopilot's cascade equals its attitude PD with the same
    gains (the tilt and rate limits do not bind for these commands, v_max is lifted), so
    the only difference left is our fixed-step integrator's truncation error: measured
    4e-5 m (midpoint) and 2e-9 m (RK4) over 3 s. Tolerance: 1 mm in position, 2 mm/s in
    velocity for the midpoint rule (25x the measured error, far below the 0.25 m
    collision radius), 1e-6 m and 2e-6 m/s for RK4.
    """
    ref_pos, ref_vel = rotorpy_reference
    model = QuadrotorFlight(QuadrotorParams(v_max=math.inf), integrator=integrator)
    ours = _fly(model, model.initial(np.zeros((1, 3)), np.zeros((1, 3))), _commands(T_ROTORPY))
    pos = np.array([st.pos[0] for st in ours])
    vel = np.array([st.vel[0] for st in ours])
    assert np.abs(ref_pos).max() > 0.5  # it did fly
    err_pos = np.abs(pos - ref_pos).max()
    err_vel = np.abs(vel - ref_vel).max()
    print(f"{integrator}: max error vs RotorPy {err_pos:.2e} m, {err_vel:.2e} m/s")
    assert err_pos < tol
    assert err_vel < 2 * tol


def test_hover_is_stable():
    """Starting in hover with a zero command it stays within 1 cm for 10 s."""
    m = QuadrotorFlight()
    start = np.array([[1.0, -2.0, 1.5]])
    st = m.initial(start, np.zeros((1, 3)))
    assert isinstance(st, QuadrotorState)
    worst = 0.0
    for _ in range(300):
        st = m.integrate(st, np.zeros((1, 3)), DT, np.ones(1, bool))
        worst = max(worst, float(np.abs(st.pos - start).max()))
    assert worst < 0.01
    np.testing.assert_allclose(st.rotor, CRAZYFLIE.hover_rotor_speed, rtol=1e-6)


@pytest.mark.parametrize(("axis", "documented"), [(0, RISE_TIME_CRAZYFLIE), (2, 0.08)])
def test_step_followed_with_documented_lag(axis, documented):
    """A 1 m/s² setpoint step: the acceleration reaches 63 % after the documented time.

    Drag is set to zero so that the realised acceleration tends to the setpoint; the model
    is sampled every sub-step (control dt = 1/240 s); overshoot stays small.
    """
    p = QuadrotorParams(k_rotor_drag=0.0, k_inflow=0.0)
    m = QuadrotorFlight(p)
    h = 1.0 / 240.0
    st = m.initial(np.zeros((1, 3)), np.zeros((1, 3)))
    cmd = np.zeros((1, 3))
    cmd[0, axis] = 1.0
    acc = []
    for _ in range(240):
        st = m.integrate(st, cmd, h, np.ones(1, bool))
        acc.append(st.acc[0, axis])
    acc = np.array(acc)
    t = (np.arange(240) + 0.5) * h  # acc is the mean over each step
    t63 = t[np.argmax(acc >= 0.632)]
    assert abs(t63 - documented) < 0.02, t63
    assert 0.97 < acc[-1] < 1.03
    assert acc.max() < 1.05  # a little overshoot at most


def test_tilt_and_rotor_limits_hold():
    """A huge command never tilts past tilt_max (plus the inner loop's small overshoot)."""
    p = QuadrotorParams(a_max=100.0, v_max=math.inf, tilt_max=math.radians(25.0))
    m = QuadrotorFlight(p)
    B = 4
    st = m.initial(np.zeros((B, 3)) + [0, 0, 5.0], np.zeros((B, 3)))
    cmds = np.array([[80.0, 0, 0], [-50, 60, 40], [30, 30, -80], [0, -90, 90]])
    worst_tilt = 0.0
    for k in range(60):
        c = cmds if k < 30 else -cmds
        st = m.integrate(st, c, DT, np.ones(B, bool))
        worst_tilt = max(worst_tilt, float(_tilt(st.quat).max()))
        assert (st.rotor >= p.rotor_speed_min).all()
        assert (st.rotor <= p.rotor_speed_max + 1e-9).all()
        np.testing.assert_allclose(np.linalg.norm(st.quat, axis=1), 1.0, atol=1e-12)
    assert math.radians(15.0) < worst_tilt < p.tilt_max + math.radians(2.0)


def test_ground_is_not_crossed():
    m = QuadrotorFlight()
    st = m.initial(np.array([[0.0, 0.0, 0.05]]), np.array([[0.0, 0.0, -1.0]]))
    for _ in range(30):
        st = m.integrate(st, np.array([[0.0, 0.0, -3.0]]), DT, np.ones(1, bool))
        assert st.pos[0, 2] >= 0.0


def _random_state(m: QuadrotorFlight, B: int, seed: int) -> tuple[QuadrotorState, np.ndarray]:
    rng = np.random.default_rng(seed)
    st = m.initial(rng.normal(size=(B, 3)) + [0, 0, 2], rng.normal(size=(B, 3)))
    for _ in range(3):
        st = m.integrate(st, rng.normal(size=(B, 3)) * 2, DT, np.ones(B, bool))
    return st, rng.normal(size=(B, 3)) * 2


def test_pure_deterministic_batch_equals_single_inactive_unchanged():
    m = QuadrotorFlight()
    B = 7
    st, cmd = _random_state(m, B, 1)
    wind = np.random.default_rng(2).normal(size=(B, 3))
    active = np.array([1, 1, 0, 1, 1, 0, 1], bool)
    before = {k: v.copy() for k, v in vars(st).items()}
    cmd0, wind0, active0 = cmd.copy(), wind.copy(), active.copy()
    a = m.integrate(st, cmd, DT, active, wind)
    b = m.integrate(st, cmd, DT, active, wind)
    for k, v in before.items():  # inputs not modified
        np.testing.assert_array_equal(getattr(st, k), v)
    np.testing.assert_array_equal(cmd, cmd0)
    np.testing.assert_array_equal(wind, wind0)
    np.testing.assert_array_equal(active, active0)
    for k in before:  # deterministic
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    for i in np.flatnonzero(~active):  # inactive: unchanged
        for k in before:
            np.testing.assert_array_equal(getattr(a, k)[i], getattr(st, k)[i])
    for i in range(B):  # batch = single, bit for bit
        one = m.integrate(st.take(i), cmd[i : i + 1], DT, active[i : i + 1], wind[i : i + 1])
        for k in before:
            np.testing.assert_array_equal(getattr(one, k)[0], getattr(a, k)[i])
    moved = active
    assert (np.abs(a.pos[moved] - st.pos[moved]).max(axis=1) > 0).all()
    np.testing.assert_allclose(a.acc[moved], (a.vel[moved] - st.vel[moved]) / DT)


def test_wind_pushes_the_drone():
    m = QuadrotorFlight()
    st = m.initial(np.zeros((1, 3)) + [0, 0, 2], np.zeros((1, 3)))
    wind = np.array([[3.0, 0.0, 0.0]])
    for _ in range(60):
        st = m.integrate(st, np.zeros((1, 3)), DT, np.ones(1, bool), wind)
    assert st.vel[0, 0] > 0.2  # rotor drag drags it downwind


def test_vehicle_yaml(tmp_path):
    f = tmp_path / "cf.yaml"
    f.write_text("mass: 0.032\ntilt_max: 0.4\n")
    p = QuadrotorParams.from_yaml(f)
    assert p.mass == 0.032 and p.tilt_max == 0.4 and p.kp_att == CRAZYFLIE.kp_att
    f.write_text("mass: -1\n")
    with pytest.raises(VehicleFileError, match=r"cf\.yaml: mass: .*greater than 0"):
        QuadrotorParams.from_yaml(f)
    f.write_text("masss: 1\n")
    with pytest.raises(VehicleFileError, match=r"cf\.yaml: masss: "):
        QuadrotorParams.from_yaml(f)
    f.write_text("rotor_speed_max: 100\n")
    with pytest.raises(VehicleFileError, match="cannot lift"):
        QuadrotorParams.from_yaml(f)
    f.write_text("tilt_max: [\n")
    with pytest.raises(VehicleFileError, match="not valid YAML"):
        QuadrotorParams.from_yaml(f)
    with pytest.raises(VehicleFileError, match=r"missing\.yaml: no such file"):
        ARDroneParams.from_yaml(tmp_path / "missing.yaml")
    f.write_text(CRAZYFLIE.to_yaml())
    assert QuadrotorParams.from_yaml(f) == CRAZYFLIE
    with pytest.raises(Exception, match="frozen"):
        CRAZYFLIE.mass = 1.0  # type: ignore[misc]


def test_mixer_inverts_the_allocation():
    p = CRAZYFLIE
    f = np.array([0.07, 0.08, 0.075, 0.071])
    r = p.rotor_positions
    thrust = f.sum()
    mx = (r[:, 1] * f).sum()
    my = (-r[:, 0] * f).sum()
    mz = (np.array(p.rotor_directions) * p.k_moment / p.k_thrust * f).sum()
    np.testing.assert_allclose(p.mixer @ [thrust, mx, my, mz], f, rtol=1e-12)
