"""The on-board people detector (nasfm.sim.people_detector) and the tracker
(nasfm.sim.tracker): field of view, occlusion, rates within their binomial bounds,
batch = single, and a tracked walker followed more closely than the raw detections."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from nasfm.sim import people_detector as PD
from nasfm.sim import tracker as TR
from nasfm.sim.range_sensor import scan_due, yaw_rotation
from nasfm.world.generate import generate
from nasfm.world.geometry import solids_of
from nasfm.world.spec import Canopy, Trunk

DT = 1.0 / 30.0
#: every visible person detected, no noise, no false positives
SURE = PD.DetectorParams(
    p_max=1.0, half_range=1000.0, sigma=0.0, sigma_rel=0.0, false_rate=0.0, false_slots=0
)


def _solids(B=1, trunks=(), canopies=()):
    env = SimpleNamespace(walls=[], trunks=list(trunks), canopies=list(canopies), bounds=None)
    return solids_of([env] * B)


def _keys(B, seed=0):
    return np.random.default_rng(seed).integers(1, 2**63, size=B, dtype=np.uint64)


def _detect(params, solids, cam, people, yaw=0.0, step=0, keys=None):
    cam = np.atleast_2d(np.asarray(cam, dtype=np.float64))
    B = cam.shape[0]
    people = np.asarray(people, dtype=np.float64).reshape(B, -1, 2)
    mask = np.ones(people.shape[:2], dtype=bool)
    keys = _keys(B) if keys is None else keys
    rot = yaw_rotation(np.broadcast_to(yaw, (B,)))
    return PD.detect(params, solids, cam, rot, people, mask, keys, np.full(B, step))


def test_a_person_behind_a_column_is_not_seen():
    cam = (0.0, 0.0, 1.5)
    column = Trunk(center=(3.0, 0.0), radius=0.5, height=4.0)
    behind, beside = (6.0, 0.0), (6.0, 1.6)  # beside: every line of sight clears the column
    for solids, want in ((_solids(), [True, True]), (_solids(trunks=[column]), [False, True])):
        for k in range(20):
            d = _detect(SURE, solids, cam, [behind, beside], step=k)
            np.testing.assert_array_equal(d.visible[0], want)
            np.testing.assert_array_equal(d.valid[0], want)
    np.testing.assert_array_equal(d.source[0], [-1, 1])
    np.testing.assert_array_equal(d.pos[0, 1], beside)  # noise-free: exact


def test_a_person_under_a_canopy_is_hidden_from_above():
    looking_down = SURE.model_copy(update={"v_fov": 180.0})
    crown = Canopy(center=(0.0, 0.0, 3.5), radius=1.5)
    cam, person = (0.5, 0.0, 6.5), (0.3, 0.0)
    assert _detect(looking_down, _solids(), cam, [person]).valid[0, 0]
    assert not _detect(looking_down, _solids(canopies=[crown]), cam, [person]).visible[0, 0]
    assert not _detect(SURE, _solids(), cam, [person]).visible[0, 0]  # below a ±45° field


def test_field_of_view_and_range():
    forward = SURE.model_copy(update={"h_fov": 90.0, "max_range": 10.0})
    az = np.radians([30.0, 60.0, 170.0, -40.0])
    people = np.column_stack([5 * np.cos(az), 5 * np.sin(az)])
    people = np.vstack([people, [[11.0, 0.0]]])  # straight ahead, too far
    d = _detect(forward, _solids(), (0.0, 0.0, 1.0), people)
    np.testing.assert_array_equal(d.visible[0], [True, False, False, True, False])
    d = _detect(forward, _solids(), (0.0, 0.0, 1.0), people, yaw=math.radians(60.0))
    np.testing.assert_array_equal(d.visible[0], [True, True, False, False, False])
    np.testing.assert_allclose(d.range[0, 0], math.hypot(5.0, 0.0), atol=1e-12)  # at 1.0 m


def _binomial_ok(k, n, p, z=4.5):
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1e-9


@pytest.mark.parametrize("r", [3.0, 9.0, 11.5])
def test_detection_rate_and_noise_within_their_bounds(r):
    """A visible person at range r: detected with p(r) over many draws; noise std sigma(r)."""
    params = PD.DetectorParams(false_rate=0.0)
    B, steps = 400, 10
    cam = np.tile([0.0, 0.0, 1.0], (B, 1))
    people = np.tile([r, 0.0], (B, 1))
    keys = _keys(B, seed=int(r * 10))
    ds = [_detect(params, _solids(B), cam, people, step=k, keys=keys) for k in range(steps)]
    assert all(d.visible.all() for d in ds)
    hit = np.array([d.valid[:, 0] for d in ds])
    p = float(PD.detection_probability(params, r))
    assert _binomial_ok(hit.sum(), hit.size, p)
    err = np.concatenate([d.pos[:, 0][d.valid[:, 0]] - [r, 0.0] for d in ds])
    s = float(params.sigma_at(r))
    n = err.size
    assert np.all(np.abs(err.mean(axis=0)) < 4.5 * s / math.sqrt(n / 2))
    assert abs((err**2).mean() / s**2 - 1.0) < 4.5 * math.sqrt(2.0 / n)
    np.testing.assert_allclose(ds[0].sigma[:, 0][ds[0].valid[:, 0]], s)


def test_false_positives_rate_and_place():
    params = PD.DetectorParams(h_fov=120.0, false_rate=0.6, false_slots=3, max_range=8.0)
    B, steps = 300, 10
    cam = np.tile([1.0, 2.0, 1.5], (B, 1))
    yaw = 0.5
    ds = [_detect(params, _solids(B), cam, np.zeros((B, 0, 2)), yaw=yaw, step=k)
          for k in range(steps)]  # fmt: skip
    valid = np.concatenate([d.valid for d in ds])
    assert valid.shape == (B * steps, 3)
    assert _binomial_ok(valid.sum(), valid.size, params.false_rate / params.false_slots)
    pos = np.concatenate([d.pos[d.valid] for d in ds]) - cam[0, :2]
    assert np.all(np.linalg.norm(pos, axis=1) <= params.max_range)
    az = np.degrees(np.angle(pos[:, 0] + 1j * pos[:, 1]) - yaw)
    assert np.all(np.abs(az) <= 60.0 + 1e-9)
    assert np.all(np.concatenate([d.source for d in ds]) == -1)
    with pytest.raises(ValidationError):
        PD.DetectorParams(false_rate=3.0, false_slots=2)


def test_detector_is_deterministic_and_batch_is_single():
    specs = [generate(t, i, 0) for i in range(2) for t in ("C", "D", "L")]
    solids = solids_of(specs)
    B = len(specs)
    cam = np.array([s.drone.position for s in specs], dtype=np.float64)
    people = np.zeros((B, 7, 2))
    mask = np.zeros((B, 7), dtype=bool)
    for b, s in enumerate(specs):
        pts = [s.companion.position] + [bot.start for bot in s.bots]
        people[b, : len(pts)], mask[b, : len(pts)] = pts, True
    rot, keys, steps = yaw_rotation(np.linspace(0, 3, B)), _keys(B), np.arange(B) + 5
    params = PD.DetectorParams(false_rate=0.5)
    ref = cam + 0.3  # an odometry estimate off the truth
    a = PD.detect(params, solids, cam, rot, people, mask, keys, steps, reference=ref)
    again = PD.detect(params, solids, cam, rot, people, mask, keys, steps, reference=ref)
    assert a.valid.any()
    for f in ("pos", "sigma", "valid", "source", "visible", "range"):
        np.testing.assert_array_equal(getattr(a, f), getattr(again, f))
    for b in range(B):
        one = PD.detect(params, solids.take([b]), cam[[b]], rot[[b]], people[[b]], mask[[b]],
                        keys[[b]], steps[[b]], reference=ref[[b]])  # fmt: skip
        for f in ("pos", "sigma", "valid", "source", "visible", "range"):
            np.testing.assert_array_equal(getattr(one, f)[0], getattr(a, f)[b])
    exact = PD.detect(SURE, solids, cam, rot, people, mask, keys, steps, reference=ref)
    seen = exact.valid[:, :7]
    np.testing.assert_allclose(exact.pos[:, :7][seen], (people + 0.3)[seen])  # placed from ref


# ----------------------------------------------------------------------------- the tracker


def _walker(seconds=40.0):
    """A recorded-like walk at 30 Hz: turns, a 3 s stop, speeds 0.8-1.4 m/s. (T, 2) m."""
    t = np.arange(0.0, seconds, DT)
    speed = 1.1 + 0.3 * np.sin(0.3 * t)
    speed[(t > 15.0) & (t < 18.0)] = 0.0
    heading = 0.8 * np.sin(0.15 * t) + 0.3 * np.sin(0.7 * t)
    vel = np.column_stack([speed * np.cos(heading), speed * np.sin(heading)])
    pos = np.cumsum(vel, axis=0) * DT
    return pos, vel


def _track_run(params, tparams, people, cam, solids, keys, frames):
    """Detect and track for ``frames`` control steps: (states, detections) per step."""
    B = cam.shape[1]
    state = TR.tracker_initial(tparams, B)
    mask = np.ones(people.shape[1:3], dtype=bool)
    rot = yaw_rotation(np.zeros(B))
    out = []
    for k in range(frames):
        steps = np.full(B, k)
        d = PD.detect(params, solids, cam[k], rot, people[k], mask, keys, steps)
        state = TR.track_step(tparams, state, d, DT, fresh=scan_due(params, steps, DT))
        out.append((state, d))
    return out


def test_tracker_follows_a_walker_closer_than_the_detections():
    pos, vel = _walker()
    T = pos.shape[0]
    offset = np.array([-2.5, 2.0, 2.0])  # the drone follows behind and beside, 2 m up
    cam = (np.column_stack([pos, np.zeros(T)]) + offset)[:, None, :]
    params = PD.DetectorParams(sigma=0.15, sigma_rel=0.03)  # 0.25 m per axis at 3.8 m
    tparams = TR.TrackerParams()
    run = _track_run(params, tparams, pos[:, None, None, :], cam, _solids(), _keys(1), T)
    raw, est, est_v, idents = [], [], [], []
    for k, (state, d) in enumerate(run):
        if d.valid[0, 0] and scan_due(params, [k], DT)[0]:
            raw.append(d.pos[0, 0] - pos[k])
        p, v, m = state.people()
        if k < 30 or not m[0].any():
            continue
        j = int(np.argmin(np.where(m[0], np.linalg.norm(p[0] - pos[k], axis=1), np.inf)))
        est.append(p[0, j] - pos[k])
        est_v.append(v[0, j] - vel[k])
        idents.append(state.ident[0, j])
    raw_rmse = float(np.sqrt(np.mean(np.sum(np.square(raw), axis=1))))
    rmse = float(np.sqrt(np.mean(np.sum(np.square(est), axis=1))))
    v_rmse = float(np.sqrt(np.mean(np.sum(np.square(est_v), axis=1))))
    assert len(est) > 0.95 * (T - 30)  # a confirmed track nearly all the time
    assert rmse < 0.6 * raw_rmse, (rmse, raw_rmse)  # measured: 0.15 against 0.34 m
    assert v_rmse < 0.4, v_rmse  # measured: 0.26 m/s
    assert np.mean(np.array(idents) == idents[0]) > 0.95  # one track, kept


def test_track_births_confirmation_and_deaths():
    """Exact lifecycle on hand-made detections: confirmed at the 3rd hit, dead after max_coast."""
    tparams = TR.TrackerParams(confirm_hits=3, max_coast=0.5)
    seen = SimpleNamespace(pos=np.array([[[1.0, 2.0]]]), sigma=np.array([[0.1]]),
                           valid=np.array([[True]]))  # fmt: skip
    none = SimpleNamespace(pos=seen.pos, sigma=seen.sigma, valid=np.array([[False]]))
    state = TR.tracker_initial(tparams, 1)
    for k in range(3):
        state = TR.track_step(tparams, state, seen, DT)
        assert state.alive[0].sum() == 1
        assert state.confirmed[0].any() == (k == 2)
    np.testing.assert_allclose(state.people()[0][0, 0], [1.0, 2.0], atol=1e-12)
    coast = 0
    while state.alive[0].any():
        state = TR.track_step(tparams, state, none, DT)
        coast += 1
    assert coast == math.floor(0.5 / DT) + 1  # unseen for more than 0.5 s
    state = TR.track_step(tparams, state, seen, DT)  # a new track, a new number
    assert state.ident[0][state.alive[0]].tolist() == [1]
    state = TR.track_step(tparams, state, none, DT)
    assert not state.alive[0].any()  # a tentative track dies at its first miss


def test_crossing_walkers_keep_their_tracks_and_batch_is_single():
    T = int(12.0 / DT)
    t = np.arange(T) * DT
    a = np.column_stack([-6.0 + 1.0 * t, np.full(T, 0.6)])
    b = np.column_stack([6.0 - 1.0 * t, np.full(T, -0.6)])
    people = np.stack([a, b], axis=1)[:, None]  # (T, 1, 2, 2)
    people = np.repeat(people, 3, axis=1)  # three environments, different noise
    cam = np.tile([0.0, -5.0, 2.5], (T, 3, 1))
    params, tparams = PD.DetectorParams(), TR.TrackerParams()
    keys = _keys(3, seed=4)
    run = _track_run(params, tparams, people, cam, _solids(3), keys, T)
    first, last = run[30][0], run[-1][0]
    for e in range(3):
        for who, path in ((0, a), (1, b)):
            p0, _, m0 = first.people()
            p1, _, m1 = last.people()
            j0 = np.argmin(np.where(m0[e], np.linalg.norm(p0[e] - path[30], axis=1), np.inf))
            j1 = np.argmin(np.where(m1[e], np.linalg.norm(p1[e] - path[-1], axis=1), np.inf))
            assert np.linalg.norm(p1[e, j1] - path[-1]) < 0.5, who
            assert first.ident[e, j0] == last.ident[e, j1], who
    one = _track_run(params, tparams, people[:, 1:2], cam[:, 1:2], _solids(1), keys[1:2], T)
    for f in ("pos", "vel", "cov", "alive", "confirmed", "ident"):
        np.testing.assert_array_equal(getattr(one[-1][0], f)[0], getattr(last, f)[1])


def test_with_companion_puts_the_fix_first_and_drops_its_track():
    tparams = TR.TrackerParams(confirm_hits=1, max_tracks=3)
    dets = SimpleNamespace(pos=np.array([[[0.1, 0.0], [4.0, 1.0]]]), sigma=np.array([[0.1, 0.1]]),
                           valid=np.array([[True, True]]))  # fmt: skip
    state = TR.track_step(tparams, TR.tracker_initial(tparams, 1), dets, DT)
    pos, vel, mask = TR.with_companion(state, [[0.0, 0.0]], [[1.0, 0.0]], exclude=0.5)
    assert pos.shape == (1, 4, 2) and mask.tolist() == [[True, False, True, False]]
    np.testing.assert_array_equal(pos[0, 0], [0.0, 0.0])
    np.testing.assert_array_equal(vel[0, 0], [1.0, 0.0])
    np.testing.assert_allclose(pos[0, 2], [4.0, 1.0])
