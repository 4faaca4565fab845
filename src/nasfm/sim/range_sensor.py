"""An on-board range sensor: rays cast from the drone against the static world of a batch.

A scanning range finder (or a coarse depth camera) on the drone's centre casts a fixed grid of
rays, defined in the drone's body frame (x forward, y left, z up): ``v_rays`` rows of
elevation, evenly spaced over ``v_fov`` (one row: the horizontal plane), times ``h_rays``
azimuths, evenly spaced over ``h_fov`` (a full 360° circle has no duplicate ray at ±180°);
azimuth is measured from x toward y, elevation up from the x-y plane. Ray ``i = row * h_rays +
col`` (row 0 the lowest). A body-to-world rotation per environment (:func:`yaw_rotation` for
the simulator's drones, whose heading is fixed) turns the grid into the world frame.

Rays hit the static world of the batch through :mod:`nasfm.world.raycast` (walls, bridge
beams, columns, trunks, canopies, the floor, the bounds' walls and ceiling; people are not
obstacles to this sensor), with its conventions: closed solids (a grazing ray hits), range 0
from inside a solid. The true range of a ray is the distance to its first hit if it is
``<= max_range``, else ``+inf`` (no return). The measured range adds Gaussian noise of
``range_sigma + range_sigma_rel * range`` (clipped at 0) to a finite true range; with
probability ``dropout`` a ray's return is lost: NaN. Hit points are ``origin + measured range *
direction`` (world frame), NaN where the range is not finite (no return or a dropout).

The noise is counter-based (:mod:`nasfm.noise`): ray ``i`` of environment ``b`` at control step
``step[b]`` draws from ``(key[b], step[b], i)`` only, so a scan never depends on the batch it is
cast in. The sensor fires at ``rate`` Hz on the control clock (:func:`scan_due`); between scans
the last one is held (:func:`update_scan`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from numba import njit, prange
from pydantic import Field, model_validator

from .._threads import threads_for
from ..config import Frozen
from ..noise import gauss2, mix64, uniform1
from ..world.geometry import Solids
from ..world.raycast import cast_culled, cull

__all__ = [
    "RangeScan",
    "RangeSensorParams",
    "body_directions",
    "scan",
    "scan_due",
    "update_scan",
    "yaw_rotation",
]

#: Salt of the range sensor's noise channel (the people's and the sensing's keys differ).
SALT_RANGE = 0x72616E6765000006
#: The most rays one scan may have.
MAX_RAYS = 65_536


class RangeSensorParams(Frozen):
    """The range sensor (see the module docstring). Defaults: a 360° 3-D scanner, 64 x 8 rays."""

    h_fov: float = Field(
        360.0, gt=0, le=360, description="horizontal field of view, degrees (360: all round)"
    )
    v_fov: float = Field(
        60.0, ge=0, le=180, description="vertical field of view, degrees, centred on the horizon"
    )
    h_rays: int = Field(64, ge=1, description="rays across the horizontal field of view, count")
    v_rays: int = Field(8, ge=1, description="rows of rays across the vertical field, count")
    max_range: float = Field(8.0, gt=0, le=1000, description="maximum range, m")
    rate: float = Field(10.0, gt=0, description="scans per second, Hz (held between scans)")
    range_sigma: float = Field(0.02, ge=0, description="range noise std at any range, m")
    range_sigma_rel: float = Field(
        0.005, ge=0, description="range noise std growing with range, m per m of range"
    )
    dropout: float = Field(
        0.01, ge=0, lt=1, description="probability that a ray's return is lost, per ray and scan"
    )

    @model_validator(mode="after")
    def _check(self) -> RangeSensorParams:
        if self.ray_count > MAX_RAYS:
            raise ValueError(
                f"h_rays x v_rays = {self.ray_count} rays is more than {MAX_RAYS}: use fewer"
            )
        return self

    @property
    def ray_count(self) -> int:
        """Rays per scan."""
        return self.h_rays * self.v_rays

    @property
    def h_resolution(self) -> float:
        """Degrees between neighbouring azimuths (the whole field for one ray)."""
        if self.h_fov >= 360.0:
            return 360.0 / self.h_rays
        return self.h_fov / max(self.h_rays - 1, 1)

    @property
    def v_resolution(self) -> float:
        """Degrees between neighbouring rows (the whole field for one row)."""
        return self.v_fov / max(self.v_rays - 1, 1)


@functools.lru_cache(maxsize=32)
def _directions(params: RangeSensorParams) -> np.ndarray:
    if params.h_fov >= 360.0:
        az = np.radians(-180.0 + params.h_resolution * np.arange(params.h_rays))
    elif params.h_rays == 1:
        az = np.zeros(1)
    else:
        az = np.radians(np.linspace(-params.h_fov / 2, params.h_fov / 2, params.h_rays))
    if params.v_rays == 1:
        el = np.zeros(1)
    else:
        el = np.radians(np.linspace(-params.v_fov / 2, params.v_fov / 2, params.v_rays))
    e, a = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    d = np.ascontiguousarray(d.reshape(-1, 3))
    d.setflags(write=False)
    return d


def body_directions(params: RangeSensorParams) -> np.ndarray:
    """(R, 3) unit ray directions in the body frame, ray ``i = row * h_rays + col`` (read-only)."""
    return _directions(params)


def yaw_rotation(yaw) -> np.ndarray:
    """(B, 3, 3) body-to-world rotations of drones yawed by ``yaw`` (B,) rad about z."""
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((yaw.shape[0], 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -s, s, c
    rot[:, 2, 2] = 1.0
    return rot


# ----------------------------------------------------------------------------- scans


@njit(cache=True, inline="always")
def _direction(m, body, i):
    """Ray ``i``'s world-frame direction under the body-to-world rotation ``m``."""
    ex, ey, ez = body[i, 0], body[i, 1], body[i, 2]
    return (
        m[0, 0] * ex + m[0, 1] * ey + m[0, 2] * ez,
        m[1, 0] * ex + m[1, 1] * ey + m[1, 2] * ez,
        m[2, 0] * ex + m[2, 1] * ey + m[2, 2] * ez,
    )


@njit(cache=True, inline="always")
def _add_noise(row, key, step, sigma, sigma_rel, dropout):
    """Measured ranges from the true ``row`` (in place): Gaussian noise, then dropouts.

    Rays ``2j`` and ``2j + 1`` share the Box-Muller pair ``gauss2(key, step, j)``, drawn only
    where one of them has a return; ray ``i``'s dropout is ``uniform1(key, step, i) < dropout``.
    """
    R = row.shape[0]
    if sigma > 0.0 or sigma_rel > 0.0:
        for j in range((R + 1) // 2):
            i = 2 * j
            t0 = row[i]
            t1 = row[i + 1] if i + 1 < R else math.inf
            if t0 == math.inf and t1 == math.inf:
                continue
            g0, g1 = gauss2(key, step, j)
            if t0 != math.inf:
                row[i] = max(t0 + (sigma + sigma_rel * t0) * g0, 0.0)
            if t1 != math.inf:
                row[i + 1] = max(t1 + (sigma + sigma_rel * t1) * g1, 0.0)
    if dropout > 0.0:
        for i in range(R):
            if uniform1(key, step, i) < dropout:
                row[i] = math.nan


@njit(cache=True, parallel=True)
def _scan_kernel(solids, origin, rot, body, tmax, keys, steps, active, noise, out_r, out_p):
    """Cast every body-frame ray of every active environment, add the noise, place the points.

    ``noise`` = (range_sigma, range_sigma_rel, dropout); rows of inactive environments are
    left as they are.
    """
    B, R = out_r.shape
    N = solids[1].shape[1]
    for b in prange(B):
        if not active[b]:
            continue
        cand = np.empty(N, dtype=np.int64)
        sph = np.empty((N, 5))
        ox, oy, oz = origin[b, 0], origin[b, 1], origin[b, 2]
        n = cull(solids, b, ox, oy, oz, tmax, cand, sph)
        m = rot[b]
        for i in range(R):
            dx, dy, dz = _direction(m, body, i)
            out_r[b, i] = cast_culled(solids, b, ox, oy, oz, dx, dy, dz, tmax, cand, sph, n)
        key = mix64(keys[b] ^ np.uint64(SALT_RANGE))
        _add_noise(out_r[b], key, steps[b], noise[0], noise[1], noise[2])
        for i in range(R):
            dx, dy, dz = _direction(m, body, i)
            t = out_r[b, i]
            s = t if math.isfinite(t) else math.nan
            out_p[b, i, 0] = ox + s * dx
            out_p[b, i, 1] = oy + s * dy
            out_p[b, i, 2] = oz + s * dz


@dataclasses.dataclass(frozen=True)
class RangeScan:
    """The latest scan of ``B`` drones (see the module docstring for the conventions).

    Attributes:
        ranges: (B, R) m, measured; +inf for no return within ``max_range``, NaN for a dropout.
        points: (B, R, 3) m, world frame, the measured hit points; NaN where ``ranges`` is not
            finite.
        step: (B,) int64, the control step each environment's scan was taken at.
    """

    ranges: np.ndarray
    points: np.ndarray
    step: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.ranges.shape[0]

    @property
    def valid(self) -> np.ndarray:
        """(B, R) bool: the rays with a return (a finite range)."""
        return np.isfinite(self.ranges)

    def body_points(self, params: RangeSensorParams) -> np.ndarray:
        """(B, R, 3) m: the measured hit points in the body frame at the scan, NaN without one."""
        with np.errstate(invalid="ignore"):
            pts = self.ranges[..., None] * body_directions(params)
        return np.where(self.valid[..., None], pts, np.nan)

    def take(self, index) -> RangeScan:
        """Select environments (index array or slice)."""
        return RangeScan(self.ranges[index], self.points[index], self.step[index])


def _batch_args(solids: Solids, origin, rotation, key, step):
    B = solids.count.shape[0]
    o = np.ascontiguousarray(origin, dtype=np.float64)
    rot = np.ascontiguousarray(rotation, dtype=np.float64)
    if o.shape != (B, 3) or rot.shape != (B, 3, 3):
        raise ValueError(f"origin must be ({B}, 3) and rotation ({B}, 3, 3): "
                         f"got {o.shape} and {rot.shape}")  # fmt: skip
    keys = np.ascontiguousarray(np.broadcast_to(np.asarray(key, dtype=np.uint64), (B,)))
    steps = np.ascontiguousarray(np.broadcast_to(np.asarray(step, dtype=np.int64), (B,)))
    return o, rot, keys, steps


def _run_scan(params, solids, o, rot, keys, steps, active, ranges, points) -> None:
    noise = np.array([params.range_sigma, params.range_sigma_rel, params.dropout])
    threads_for(solids.count.shape[0])
    _scan_kernel(solids.arrays, o, rot, body_directions(params), float(params.max_range),
                 keys, steps, active, noise, ranges, points)  # fmt: skip


def scan(params: RangeSensorParams, solids: Solids, origin, rotation, key, step) -> RangeScan:
    """One scan of every drone of a batch, now.

    Args:
        params: the sensor.
        solids: the static world of ``B`` environments (``world.solids``).
        origin: (B, 3) m, world frame: the sensor (the drone's true position).
        rotation: (B, 3, 3) body-to-world rotations (:func:`yaw_rotation`).
        key: (B,) uint64, the environments' noise keys (``world.noise_key``).
        step: (B,) int, the control step (the noise counter).
    """
    o, rot, keys, steps = _batch_args(solids, origin, rotation, key, step)
    B, R = o.shape[0], params.ray_count
    ranges, points = np.empty((B, R)), np.empty((B, R, 3))
    _run_scan(params, solids, o, rot, keys, steps, np.ones(B, dtype=np.bool_), ranges, points)
    return RangeScan(ranges, points, steps.copy())


def scan_due(params: RangeSensorParams, step, dt: float) -> np.ndarray:
    """(B,) bool: the sensor fires at control step ``step`` (the first step and then at ``rate``).

    Scan ``n`` is taken at the first control step ``k`` with ``k * dt >= n / rate``; at a rate
    of ``1 / dt`` or more, every step.
    """
    k = np.asarray(step, dtype=np.int64)
    n_now = np.floor(k * dt * params.rate + 1e-9)
    n_before = np.floor((k - 1) * dt * params.rate + 1e-9)
    return (k <= 0) | (n_now != n_before)


def update_scan(
    params: RangeSensorParams,
    previous: RangeScan | None,
    solids: Solids,
    origin,
    rotation,
    key,
    step,
    dt: float,
) -> RangeScan:
    """The scan the controller has at control step ``step``: fresh where due, else held.

    Pure: ``previous`` is not modified. Without a previous scan every environment scans.
    Arguments as :func:`scan`; ``dt``: the control step, s.
    """
    o, rot, keys, steps = _batch_args(solids, origin, rotation, key, step)
    if previous is None:
        return scan(params, solids, o, rot, keys, steps)
    due = np.ascontiguousarray(scan_due(params, steps, dt), dtype=np.bool_)
    ranges, points = previous.ranges.copy(), previous.points.copy()
    _run_scan(params, solids, o, rot, keys, steps, due, ranges, points)
    return RangeScan(ranges, points, np.where(due, steps, previous.step))
