"""Sensing models (nasfm.sim.sensing) and wind (nasfm.sim.wind)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from nasfm.sim import sensing as S
from nasfm.sim import wind as W

DT = 1.0 / 30.0


def _keys(B: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 2**63, size=B, dtype=np.uint64)


def _run_observe(params, pos_seq, vel_seq, keys, steps0=0):
    """Observe a (T, B, 3) sequence; returns the (T, B, 3) observed positions, velocities."""
    st = S.sensing_initial(params, pos_seq[0], vel_seq[0], DT)
    out_p, out_v = [], []
    B = keys.shape[0]
    for t in range(pos_seq.shape[0]):
        p, v, st = S.observe(params, st, pos_seq[t], vel_seq[t], np.full(B, steps0 + t), keys, DT)
        out_p.append(p)
        out_v.append(v)
    return np.array(out_p), np.array(out_v)


def _trajectory(T: int, B: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    vel = rng.normal(size=(T, B, 3))
    pos = np.cumsum(vel, axis=0) * DT
    return pos, vel


MODES = [
    S.SensingParams(mode="mocap", mocap_latency=0.015, mocap_dropout=0.2),
    S.SensingParams(mode="onboard"),
    S.SensingParams(mode="onboard", velocity="differentiate"),
]


@pytest.mark.parametrize("params", MODES, ids=["mocap", "onboard-flow", "onboard-diff"])
def test_seeded_and_batch_independent(params):
    """Environment b's observations depend on its key and step only, not on its batch."""
    B, T = 6, 20
    keys = _keys(B)
    pos, vel = _trajectory(T, B)
    p_all, v_all = _run_observe(params, pos, vel, keys)
    p_again, v_again = _run_observe(params, pos, vel, keys)
    np.testing.assert_array_equal(p_all, p_again)  # deterministic
    np.testing.assert_array_equal(v_all, v_again)
    for b in (0, 4):
        p1, v1 = _run_observe(params, pos[:, b : b + 1], vel[:, b : b + 1], keys[b : b + 1])
        np.testing.assert_array_equal(p1[:, 0], p_all[:, b])
        np.testing.assert_array_equal(v1[:, 0], v_all[:, b])
    other, _ = _run_observe(params, pos, vel, _keys(B, seed=9))
    assert not np.array_equal(other, p_all)  # another key, other noise
    assert not np.allclose(p_all, pos)  # it is noisy


def test_counter_noise_is_a_function_of_key_and_step():
    keys = _keys(5)
    a = S.counter_normals(keys, np.arange(5), 123, 4)
    b = S.counter_normals(keys[[3, 1]], np.array([3, 1]), 123, 4)
    np.testing.assert_array_equal(a[[3, 1]], b)
    assert not np.array_equal(S.counter_normals(keys, np.arange(5) + 1, 123, 4), a)
    assert not np.array_equal(S.counter_normals(keys, np.arange(5), 124, 4), a)


def test_observe_is_pure():
    params = MODES[0]
    B = 4
    pos, vel = _trajectory(2, B)
    st = S.sensing_initial(params, pos[0], vel[0], DT)
    snap = {k: v.copy() for k, v in vars(st).items()}
    p0, v0, keys = pos[1].copy(), vel[1].copy(), _keys(B)
    S.observe(params, st, pos[1], vel[1], np.ones(B, int), keys, DT)
    for k, v in snap.items():
        np.testing.assert_array_equal(getattr(st, k), v)
    np.testing.assert_array_equal(pos[1], p0)
    np.testing.assert_array_equal(vel[1], v0)


def test_exact_is_the_truth():
    pos, vel = _trajectory(5, 3)
    p, v = _run_observe(S.SensingParams(), pos, vel, _keys(3))
    np.testing.assert_array_equal(p, pos)
    np.testing.assert_array_equal(v, vel)


@pytest.mark.parametrize("k", [0, 1, 3])
def test_mocap_latency_delays_by_whole_samples(k):
    """A latency of k control steps returns the position of k steps before."""
    params = S.SensingParams(mode="mocap", mocap_latency=k * DT, mocap_sigma=0, mocap_dropout=0)
    T, B = 12, 2
    pos, vel = _trajectory(T, B)
    p, v = _run_observe(params, pos, vel, _keys(B))
    np.testing.assert_allclose(p[k:], pos[: T - k], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[k + 1 :], (pos[1 : T - k] - pos[: T - k - 1]) / DT, atol=1e-9)


def test_mocap_fractional_latency_and_dropouts():
    params = S.SensingParams(mode="mocap", mocap_latency=0.5 * DT, mocap_sigma=0, mocap_dropout=0)
    pos, vel = _trajectory(6, 1)
    p, _ = _run_observe(params, pos, vel, _keys(1))
    np.testing.assert_allclose(p[1:], 0.5 * (pos[1:] + pos[:-1]), atol=1e-12)
    # dropouts hold the last sample; about the given fraction is lost
    params = S.SensingParams(mode="mocap", mocap_latency=0, mocap_sigma=0, mocap_dropout=0.3)
    T, B = 40, 200
    pos, vel = _trajectory(T, B)
    p, _ = _run_observe(params, pos, vel, _keys(B))
    held = np.all(p[1:] == p[:-1], axis=2)
    fresh = np.all(p == pos, axis=2)
    assert np.all(held[:, :] | fresh[1:])
    assert abs(held.mean() - 0.3) < 0.03


def test_onboard_drift_is_a_random_walk():
    """After T seconds the drift's std is sigma sqrt(T) (horizontal and vertical)."""
    params = S.SensingParams(mode="onboard")
    B, steps = 4000, 90  # 3 s
    zeros = np.zeros((B, 3))
    st = S.sensing_initial(params, zeros, zeros, DT)
    keys = _keys(B, 5)
    for t in range(steps):
        p, v, st = S.observe(params, st, zeros, zeros, np.full(B, t), keys, DT)
    T = steps * DT
    std = p.std(axis=0)
    rel = 4.0 / math.sqrt(2 * B)  # 4 standard errors of a sample std
    np.testing.assert_allclose(std[:2], params.drift_h * math.sqrt(T), rtol=rel)
    np.testing.assert_allclose(std[2], params.drift_v * math.sqrt(T), rtol=rel)
    np.testing.assert_allclose(v.std(axis=0), params.flow_sigma, rtol=rel)
    assert np.abs(p.mean(axis=0)).max() < 4 * std.max() / math.sqrt(B)


def test_people_noise():
    params = S.SensingParams(people_sigma=0.1)
    keys = _keys(300)
    people = np.zeros((300, 4, 3))
    a = S.observe_people(params, people, np.zeros(300, int), keys)
    assert a.shape == people.shape and (people == 0).all()
    assert abs(a.std() - 0.1) < 0.01
    np.testing.assert_array_equal(
        S.observe_people(params, people[5:6], np.zeros(1, int), keys[5:6])[0], a[5]
    )
    np.testing.assert_array_equal(S.observe_people(S.SensingParams(), people, 0, keys), people)


def test_command_latency():
    n = 3
    params = S.SensingParams(command_latency=n)
    B, T = 2, 10
    cmds = np.random.default_rng(0).normal(size=(T, B, 3))
    st = S.sensing_initial(params, np.zeros((B, 3)), np.zeros((B, 3)), DT)
    out = []
    for t in range(T):
        c0 = cmds[t].copy()
        d, st = S.delay_command(params, st, cmds[t])
        np.testing.assert_array_equal(cmds[t], c0)
        out.append(d)
    out = np.array(out)
    np.testing.assert_array_equal(out[:n], 0.0)
    np.testing.assert_array_equal(out[n:], cmds[: T - n])
    d, _ = S.delay_command(S.SensingParams(), st, cmds[0])
    np.testing.assert_array_equal(d, cmds[0])


def test_params_are_validated():
    with pytest.raises(ValidationError):
        S.SensingParams(mode="gps")
    with pytest.raises(ValidationError):
        S.SensingParams(mocap_sigmaa=1.0)
    assert S.SENSING_MODES["mocap"] is S.SensingMode.MOCAP


def test_wind_none_and_steady():
    B = 3
    z = np.zeros((B, 3))
    keys = _keys(B)
    w, st = W.wind_step(W.WindParams(), W.wind_initial(W.WindParams(), z, keys), z, z, 0, keys, DT)
    np.testing.assert_array_equal(w, 0.0)
    p = W.WindParams(mode="steady", mean=(2.0, -1.0, 0.0))
    w, _ = W.wind_step(p, st, z, z, np.zeros(B, int), keys, DT)
    np.testing.assert_array_equal(w, np.tile([2.0, -1.0, 0.0], (B, 1)))


def test_dryden_gusts_statistics_and_batch_independence():
    """Std and correlation time of the gusts match MIL-F-8785C's sigma and L / V."""
    p = W.WindParams(mode="gusts", mean=(5.0, 0.0, 0.0), w20=5.0)
    B, T = 4000, 240
    pos = np.zeros((B, 3)) + [0.0, 0.0, 3.048]  # 10 ft
    vel = np.zeros((B, 3))  # airspeed = the mean wind, 5 m/s
    keys = _keys(B, 7)
    st = W.wind_initial(p, pos, keys)
    series = [st.gust]
    for t in range(T):
        w, st = W.wind_step(p, st, pos, vel, np.full(B, t), keys, DT)
        series.append(w - np.array(p.mean))
    g = np.array(series)  # (T+1, B, 3)
    sh, lh, sw, lw = W.dryden_scales(3.048, 5.0)
    assert sh == pytest.approx(sw / (0.177 + 0.000823 * 10) ** 0.4)
    assert lw == pytest.approx(3.048) and lh == pytest.approx(10 / 0.18523**1.2 * 0.3048)
    std = g.reshape(-1, 3).std(axis=0)  # stationary from the start
    np.testing.assert_allclose(std, [sh, sh, sw], rtol=4.0 / math.sqrt(2 * B))
    for axis, L in ((0, lh), (2, lw)):
        lag = max(1, round(0.5 * L / 5.0 / DT))  # about half a correlation time
        x = g[:, :, axis]
        rho = (x[lag:] * x[:-lag]).mean() / (x * x).mean()
        tau = -lag * DT / math.log(rho)
        print(f"axis {axis}: correlation time {tau:.3f} s, expected {L / 5.0:.3f} s")
        assert tau == pytest.approx(L / 5.0, rel=0.1), (axis, tau)
    # batch independence
    st1 = W.wind_initial(p, pos[3:4], keys[3:4])
    np.testing.assert_array_equal(st1.gust[0], series[0][3])
    w1, _ = W.wind_step(p, st1, pos[3:4], vel[3:4], np.zeros(1, int), keys[3:4], DT)
    np.testing.assert_array_equal(w1[0] - np.array(p.mean), series[1][3])
