"""The ray caster (nasfm.world.raycast) and the on-board range sensor (nasfm.sim.range_sensor).

The caster is checked against an independent reference: sphere tracing of the obstacle core's
signed distance (``geometry.nearest``), in numpy, on every primitive with random rays; rays that
start inside or graze a surface against their exact answers.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from nasfm.sim import range_sensor as RS
from nasfm.world import raycast
from nasfm.world.generate import generate
from nasfm.world.geometry import nearest, solids_of
from nasfm.world.spec import Bounds, Canopy, Trunk, Wall

DT = 1.0 / 30.0
EXACT = RS.RangeSensorParams(range_sigma=0.0, range_sigma_rel=0.0, dropout=0.0)


def _env(walls=(), trunks=(), canopies=(), bounds=None):
    return SimpleNamespace(walls=list(walls), trunks=list(trunks), canopies=list(canopies),
                           bounds=bounds)  # fmt: skip


def _solids(*envs):
    return solids_of(list(envs) or [_env()])


def _sphere_trace(solids, origin, dirs, max_range, eps=1e-11, iters=40_000):
    """Reference ranges (B, Q): march each ray by the signed distance of the static world."""
    B, Q, _ = dirs.shape
    t = np.zeros((B, Q))
    done = np.zeros((B, Q), dtype=bool)
    hit = np.zeros((B, Q), dtype=bool)
    for _ in range(iters):
        if done.all():
            break
        pts = origin[:, None, :] + t[..., None] * dirs
        d = nearest(solids, pts)[1]
        now_hit = ~done & (d <= eps)
        hit |= now_hit
        done |= now_hit
        t = np.where(done, t, t + d)
        done |= t > max_range
    assert done.all(), "the reference did not converge"
    return np.where(hit & (t <= max_range), t, np.inf)


def _random_rays(rng, B, Q, lo, hi):
    origin = rng.uniform(lo, hi, size=(B, 3))
    dirs = rng.normal(size=(B, Q, 3))
    return origin, dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


#: name -> (environment, a box its surfaces lie in: half the random rays aim into it)
PRIMITIVES = {
    "wall": (
        _env(walls=[Wall(center=(0.3, -0.2, 1.0), size=(3.0, 0.4, 2.0), yaw=0.7)]),
        (-1.0, -1.4, 0.0),
        (1.6, 1.0, 2.0),
    ),
    "beam": (
        _env(walls=[Wall(center=(0.0, 0.0, 2.4), size=(5.0, 0.5, 0.4), yaw=1.9)]),
        (-1.2, -2.6, 2.2),
        (1.2, 2.6, 2.6),
    ),
    "trunk": (
        _env(trunks=[Trunk(center=(0.2, 0.1), radius=0.6, height=3.0)]),
        (-0.4, -0.5, 0.0),
        (0.8, 0.7, 3.0),
    ),
    "canopy": (
        _env(canopies=[Canopy(center=(0.0, 0.3, 2.8), radius=1.4)]),
        (-1.4, -1.1, 1.4),
        (1.4, 1.7, 4.2),
    ),
    "floor": (_env(), (-3.0, -3.0, 0.0), (3.0, 3.0, 0.0)),
    "room": (
        _env(bounds=Bounds(min=(-2.5, -2.0, 0.0), max=(2.5, 3.0, 2.5))),
        (-2.5, -2.0, 0.0),
        (2.5, 3.0, 2.5),
    ),
}


@pytest.mark.parametrize("name", list(PRIMITIVES))
def test_random_rays_match_sphere_tracing(name):
    """Every primitive, random origins (some inside it) and directions: within 1e-6 m."""
    env, lo, hi = PRIMITIVES[name]
    rng = np.random.default_rng(len(name))
    solids = _solids(*[env] * 60)  # one origin per environment
    origin, dirs = _random_rays(rng, 60, 40, (-3.0, -3.0, 0.05), (3.0, 3.0, 3.5))
    aim = rng.uniform(lo, hi, size=(60, 20, 3)) - origin[:, None, :]
    dirs[:, :20] = aim / np.linalg.norm(aim, axis=-1, keepdims=True)
    got = raycast.cast(solids, origin, dirs, max_range=12.0)
    want = _sphere_trace(solids, origin, dirs, 12.0)
    assert np.isfinite(got).mean() > 0.3  # the rays do meet things
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=0, atol=1e-6)


def test_generated_worlds_match_sphere_tracing():
    """Mixed worlds as the generators make them (columns, bridges, trees, the Lab's room)."""
    specs = [generate(t, i, 0) for t in ("K", "L", "M", "C", "Lab") for i in range(2)]
    solids = solids_of(specs)
    rng = np.random.default_rng(3)
    origin = np.array([s.drone.position for s in specs], dtype=np.float64)
    dirs = rng.normal(size=(len(specs), 200, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    got = raycast.cast(solids, origin, dirs, max_range=10.0)
    want = _sphere_trace(solids, origin, dirs, 10.0)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=0, atol=1e-6)


def _one(env, origin, direction, max_range=100.0) -> float:
    d = np.asarray(direction, dtype=np.float64)
    return float(raycast.cast(_solids(env), np.array([origin], float), d[None, None])[0, 0])


WALL = _env(walls=[Wall(center=(0.0, 0.0, 1.0), size=(2.0, 2.0, 2.0))])
TRUNK = _env(trunks=[Trunk(center=(0.0, 0.0), radius=0.5, height=2.0)])
BALL = _env(canopies=[Canopy(center=(0.0, 0.0, 2.0), radius=1.0)])
ROOM = _env(bounds=Bounds(min=(0.0, 0.0, 0.0), max=(5.0, 5.0, 2.5)))


@pytest.mark.parametrize(
    ("env", "origin"),
    [(WALL, (0.2, -0.3, 1.5)), (WALL, (1.0, 0.0, 1.0)), (TRUNK, (0.1, 0.2, 1.0)),
     (TRUNK, (0.0, 0.0, 2.0)), (BALL, (0.3, 0.0, 2.5)), (BALL, (0.0, 0.0, 3.0)),
     (_env(), (1.0, 2.0, 0.0)), (_env(), (1.0, 2.0, -0.5)), (ROOM, (6.0, 1.0, 1.0)),
     (ROOM, (1.0, 1.0, 2.5))],
    ids=["wall-in", "wall-face", "trunk-in", "trunk-top", "ball-in", "ball-surface",
         "floor-on", "floor-below", "room-outside", "room-ceiling"],
)  # fmt: skip
def test_rays_from_inside_a_solid_have_range_zero(env, origin):
    for direction in ((1, 0, 0), (0, 0, 1), (-0.3, 0.5, -0.8)):
        assert _one(env, origin, direction) == 0.0


S2 = 1.0 / math.sqrt(2.0)


@pytest.mark.parametrize(
    ("env", "origin", "direction", "expected"),
    [(BALL, (-5.0, 0.0, 3.0), (1, 0, 0), 5.0),  # tangent to the sphere at its top
     (TRUNK, (-4.0, 0.5, 1.0), (1, 0, 0), 4.0),  # tangent to the cylinder's side
     (TRUNK, (-4.0, 0.0, 2.0), (1, 0, 0), 3.5),  # along the top disc's plane
     (TRUNK, (0.5, 0.0, 5.0), (0, 0, -1), 3.0),  # down the side's rim
     (WALL, (-5.0, 1.0, 0.5), (1, 0, 0), 4.0),  # along a face
     (WALL, (-5.0, 1.0, 2.0), (1, 0, 0), 4.0),  # along an edge
     (WALL, (-3.0, -1.0, 1.0), (S2, S2, 0), 2.0 / S2),  # through one corner only
     (_env(), (0.0, 0.0, 2.0), (0, 0, -1), 2.0),
     (ROOM, (1.0, 1.0, 1.0), (0, 0, 1), 1.5),
     (ROOM, (1.0, 1.0, 1.0), (0, -1, 0), 1.0)],
    ids=["ball-tangent", "trunk-tangent", "trunk-top-plane", "trunk-rim", "wall-face",
         "wall-edge", "wall-corner", "floor", "ceiling", "room-wall"],
)  # fmt: skip
def test_grazing_rays_hit_at_the_touching_point(env, origin, direction, expected):
    assert _one(env, origin, direction) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("env", "origin", "direction"),
    [(BALL, (-5.0, 0.0, 3.0 + 1e-9), (1, 0, 0)), (TRUNK, (-4.0, 0.5 + 1e-9, 1.0), (1, 0, 0)),
     (TRUNK, (-4.0, 0.0, 2.0 + 1e-9), (1, 0, 0)), (WALL, (-5.0, 1.0 + 1e-9, 0.5), (1, 0, 0)),
     (WALL, (-3.0, -1.0 + 1e-9, 1.0), (S2, S2, 0))],
    ids=["ball", "trunk-side", "trunk-top", "wall-face", "wall-corner"],
)  # fmt: skip
def test_rays_just_past_a_surface_miss(env, origin, direction):
    assert _one(env, origin, direction, max_range=100.0) == math.inf


def test_max_range_and_cast_ray_agree():
    """A hit at exactly max_range counts, beyond it is no return; the scalar casters agree."""
    o = np.array([[0.0, 0.0, 2.0]])
    down = np.array([[[0.0, 0.0, -1.0]]])
    assert raycast.cast(_solids(), o, down, max_range=2.0)[0, 0] == 2.0
    assert raycast.cast(_solids(), o, down, max_range=1.999)[0, 0] == math.inf
    solids = _solids(PRIMITIVES["canopy"][0], PRIMITIVES["wall"][0])
    rng = np.random.default_rng(5)
    origin, dirs = _random_rays(rng, 2, 50, (-3.0, -3.0, 0.1), (3.0, 3.0, 3.0))
    batched = raycast.cast(solids, origin, dirs, 6.0)
    for b in range(2):
        for i in range(50):
            t = raycast.cast_ray(solids.arrays, b, *origin[b], *dirs[b, i], 6.0)
            assert t == pytest.approx(batched[b, i], abs=1e-12)  # cast renormalises
            for reach in (0.5, 2.0, 6.0):
                assert raycast.blocked(solids.arrays, b, *origin[b], *dirs[b, i], reach) == (
                    t < reach
                )


# ----------------------------------------------------------------------------- the sensor


def test_ray_grid_in_the_body_frame():
    p = RS.RangeSensorParams(h_fov=360, h_rays=8, v_fov=60, v_rays=3)
    d = RS.body_directions(p)
    assert d.shape == (24, 3) and p.ray_count == 24
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arcsin(d[:, 2]))
    np.testing.assert_allclose(az[:8], -180.0 + 45.0 * np.arange(8), atol=1e-9)  # no duplicate
    np.testing.assert_allclose(el[::8], [-30.0, 0.0, 30.0], atol=1e-9)  # row 0 the lowest
    q = RS.RangeSensorParams(h_fov=90, h_rays=3, v_rays=1)
    az = np.degrees(np.arctan2(RS.body_directions(q)[:, 1], RS.body_directions(q)[:, 0]))
    np.testing.assert_allclose(az, [-45.0, 0.0, 45.0], atol=1e-9)
    assert q.h_resolution == 45.0
    with pytest.raises(ValidationError):
        RS.RangeSensorParams(h_rays=1000, v_rays=1000)
    with pytest.raises(ValidationError):
        RS.RangeSensorParams(max_range=-1.0)


def _scan_world(B=3):
    specs = [generate(t, i, 0) for i in range(B) for t in ("C", "L", "Lab")][:B]
    solids = solids_of(specs)
    origin = np.array([s.drone.position for s in specs], dtype=np.float64)
    keys = np.arange(1, B + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    return solids, origin, keys


def test_exact_scan_is_the_cast_of_the_rotated_grid():
    solids, origin, keys = _scan_world(3)
    yaw = np.array([0.0, 0.4, -2.0])
    rot = RS.yaw_rotation(yaw)
    s = RS.scan(EXACT, solids, origin, rot, keys, np.zeros(3, dtype=np.int64))
    dirs = np.einsum("bij,rj->bri", rot, RS.body_directions(EXACT))
    want = raycast.cast(solids, origin, dirs, EXACT.max_range)
    np.testing.assert_array_equal(np.isinf(s.ranges), np.isinf(want))
    np.testing.assert_allclose(s.ranges, want, rtol=0, atol=1e-9)  # rounding of the rotation
    ok = s.valid
    assert ok.any() and not ok.all()
    want = origin[:, None, :] + np.where(ok, s.ranges, 0.0)[..., None] * dirs
    np.testing.assert_allclose(s.points[ok], want[ok], atol=1e-9)
    assert np.isnan(s.points[~ok]).all()
    body = s.body_points()
    np.testing.assert_allclose(np.einsum("bij,brj->bri", rot, body)[ok],
                               (s.points - origin[:, None, :])[ok], atol=1e-9)  # fmt: skip


def _rotations(rng, B):
    """(B, 3, 3) random proper rotations (a tilted drone too)."""
    q, r = np.linalg.qr(rng.normal(size=(B, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1.0
    return q


@pytest.mark.parametrize(
    "grid",
    [{}, {"h_fov": 350.0, "h_rays": 37, "v_fov": 170.0, "v_rays": 5},
     {"h_fov": 90.0, "h_rays": 31, "v_rays": 1}, {"h_fov": 360.0, "h_rays": 3, "v_rays": 2},
     {"h_fov": 200.0, "h_rays": 1, "v_fov": 180.0, "v_rays": 9},
     {"h_rays": 360, "v_fov": 120.0, "v_rays": 60}],
    ids=["default", "wide-wrap", "planar", "coarse", "one-column", "fine"],
)  # fmt: skip
def test_the_scan_misses_no_solid(grid):
    """The scan tests each solid only on rays near it: it equals casting every ray at all."""
    p = EXACT.model_copy(update=grid)
    specs = [generate(t, i, 0) for i in range(2) for t in ("K", "L", "M", "C", "Lab", "D")]
    solids = solids_of(specs)
    rng = np.random.default_rng(len(grid))
    origin = np.array([s.drone.position for s in specs]) + rng.uniform(-2, 2, (len(specs), 3))
    origin[:, 2] = np.abs(origin[:, 2])
    rot = _rotations(rng, len(specs))
    got = RS.scan(p, solids, origin, rot, np.ones(len(specs), np.uint64), 0).ranges
    dirs = np.einsum("bij,rj->bri", rot, RS.body_directions(p))
    want = raycast.cast(solids, origin, dirs, p.max_range)
    assert np.isfinite(want).any()
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-9)


NOISY = RS.RangeSensorParams(range_sigma=0.05, range_sigma_rel=0.02, dropout=0.2)


def test_scan_is_deterministic_and_batch_is_single():
    solids, origin, keys = _scan_world(3)
    rot = RS.yaw_rotation(np.array([0.1, 0.2, 0.3]))
    steps = np.array([4, 9, 4])
    a = RS.scan(NOISY, solids, origin, rot, keys, steps)
    b = RS.scan(NOISY, solids, origin, rot, keys, steps)
    np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(a.points, b.points)
    for e in range(3):
        one = RS.scan(NOISY, solids.take([e]), origin[[e]], rot[[e]], keys[[e]], steps[[e]])
        np.testing.assert_array_equal(one.ranges[0], a.ranges[e])
        np.testing.assert_array_equal(one.points[0], a.points[e])
    later = RS.scan(NOISY, solids, origin, rot, keys, steps + 1)
    assert not np.array_equal(later.ranges[a.valid & later.valid], a.ranges[a.valid & later.valid])


def test_noise_and_dropouts_have_their_stated_statistics():
    """A drone in a closed room: every ray has a return; residuals and dropouts over many scans."""
    room = _env(bounds=Bounds(min=(-3.0, -4.0, 0.0), max=(5.0, 3.0, 3.0)))
    solids = _solids(room)
    origin, rot = np.array([[0.5, -0.5, 1.5]]), RS.yaw_rotation([0.3])
    true = RS.scan(EXACT, solids, origin, rot, [7], [0]).ranges[0]
    assert np.isfinite(true).all() and true.min() > 1.0
    n_scans = 200
    meas = np.array([RS.scan(NOISY, solids, origin, rot, [7], [k]).ranges[0]
                     for k in range(n_scans)])  # fmt: skip
    lost = np.isnan(meas)
    n, p = lost.size, NOISY.dropout
    assert abs(lost.sum() - n * p) < 4.5 * math.sqrt(n * p * (1 - p))
    z = (meas - true) / (NOISY.range_sigma + NOISY.range_sigma_rel * true)
    zk = z[~lost]
    m = zk.size
    assert abs(zk.mean()) < 4.5 / math.sqrt(m)
    assert abs(zk.var() - 1.0) < 4.5 * math.sqrt(2.0 / m)
    assert abs(np.mean(np.abs(zk) > 2.0) - 0.0455) < 4.5 * math.sqrt(0.0455 * 0.9545 / m)
    pair = ~np.isnan(z[:, 0::2]) & ~np.isnan(z[:, 1::2])  # neighbouring rays
    r = np.corrcoef(z[:, 0::2][pair], z[:, 1::2][pair])[0, 1]
    assert abs(r) < 4.5 / math.sqrt(pair.sum())
    across = np.corrcoef(zk[:-1], zk[1:])[0, 1]
    assert abs(across) < 4.5 / math.sqrt(m)


def test_rate_and_held_scans():
    p = NOISY.model_copy(update={"rate": 10.0})
    due = RS.scan_due(p, np.arange(10), DT)
    np.testing.assert_array_equal(np.flatnonzero(due), [0, 3, 6, 9])
    assert RS.scan_due(p.model_copy(update={"rate": 60.0}), np.arange(5), DT).all()
    solids, origin, keys = _scan_world(2)
    rot = RS.yaw_rotation([0.0, 0.0])
    scan = None
    for k in range(5):
        steps = np.array([k, k + 2])  # the second environment is two steps ahead
        scan = RS.update_scan(p, scan, solids, origin + 0.01 * k, rot, keys, steps, DT)
        fresh = RS.scan(p, solids, origin + 0.01 * k, rot, keys, steps)
        for e in range(2):
            if RS.scan_due(p, steps[e : e + 1], DT)[0] or k == 0:
                np.testing.assert_array_equal(scan.ranges[e], fresh.ranges[e])
                assert scan.step[e] == steps[e]
    np.testing.assert_array_equal(scan.step, [3, 6])
