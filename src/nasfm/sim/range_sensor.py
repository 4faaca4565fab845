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
probability ``dropout`` a ray's return is lost: NaN. Hit points (:attr:`RangeScan.points`) are
``origin + measured range * direction`` (world frame), NaN where the range is not finite (no
return or a dropout).

The noise is counter-based (:mod:`nasfm.noise`): the scan of environment ``b`` at control step
``step[b]`` draws from ``(key[b], step[b])`` only — ray ``i``'s normal is
``normal1(key, step, i)``, the gaps between lost rays are geometric, the ``k``-th from
``uniform1(key, step, k)`` — so a scan never depends on the batch it is cast in. The sensor
fires at ``rate`` Hz on the control clock (:func:`scan_due`); between scans the last one is
held (:func:`update_scan`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from numba import njit, prange
from pydantic import Field, model_validator

from .._arrays import batch_vector
from .._threads import threads_for
from ..config import Frozen
from ..noise import mix64, normal1, uniform1
from ..world.geometry import Solids
from ..world.raycast import bounding_sphere, ray_bounds, ray_floor, ray_solid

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
    """The range sensor (see the module docstring). Defaults: a 360° 3-D scanner, 64 x 10 rays
    over ±60° (a narrower ±30° leaves a ceiling close above the drone unseen: it rose into the
    Lab's ceiling on the sensed world, ``experiments/onboard_sensing.py``)."""

    h_fov: float = Field(
        360.0, gt=0, le=360, description="horizontal field of view, degrees (360: all round)"
    )
    v_fov: float = Field(
        120.0, ge=0, le=180, description="vertical field of view, degrees, centred on the horizon"
    )
    h_rays: int = Field(64, ge=1, description="rays across the horizontal field of view, count")
    v_rays: int = Field(10, ge=1, description="rows of rays across the vertical field, count")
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


def _grid(params: RangeSensorParams) -> np.ndarray:
    """The ray grid for the scan kernel: h_rays, v_rays, first azimuth and its step, first
    elevation and its step (rad), 1.0 for a full circle."""
    full = params.h_fov >= 360.0
    az0 = -math.pi if full else -math.radians(params.h_fov) / 2
    el0 = -math.radians(params.v_fov) / 2 if params.v_rays > 1 else 0.0
    return np.array([params.h_rays, params.v_rays, az0, math.radians(params.h_resolution), el0,
                     math.radians(params.v_resolution) or 1.0, float(full)])  # fmt: skip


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


@njit(cache=True, error_model="numpy", inline="always")
def _direction(m, body, i):
    """Ray ``i``'s world-frame direction under the body-to-world rotation ``m``."""
    ex, ey, ez = body[i, 0], body[i, 1], body[i, 2]
    return (
        m[0, 0] * ex + m[0, 1] * ey + m[0, 2] * ez,
        m[1, 0] * ex + m[1, 1] * ey + m[1, 2] * ez,
        m[2, 0] * ex + m[2, 1] * ey + m[2, 2] * ez,
    )


@njit(cache=True, error_model="numpy", inline="always")
def _next_dropout(i, k, key, step, log_keep, R):
    """The ray after ``i`` whose return is lost (``>= R``: none), drawn by the ``k``-th gap.

    The gaps between lost rays are geometric (``P(gap >= g) = (1 - dropout) ** g``), so every
    ray is lost independently with probability ``dropout``: ``log_keep = log(1 - dropout)``.
    """
    gap = math.log1p(-uniform1(key, step, k)) / log_keep
    return R if gap >= R - i else i + 1 + int(math.floor(gap))


@njit(cache=True, error_model="numpy", inline="always")
def _window(lo, hi, first, step, n):
    """Indices ``[i0, i1]`` of the grid ``first + i * step`` (i < n) that may lie in [lo, hi].

    One index of slack on each side covers rounding; an empty window has ``i0 > i1``.
    """
    if n == 1:
        return 0, 0
    i0 = max(int(math.floor((lo - first) / step)) - 1, 0)
    i1 = min(int(math.ceil((hi - first) / step)) + 1, n - 1)
    return i0, i1


@njit(cache=True, error_model="numpy", inline="always")
def _solid_into_row(row, dirs, kind, p, ox, oy, oz, m, g, tmax):
    """Lower ``row``'s ranges by one solid, testing only the rays its bounding sphere may meet.

    ``g`` = (h_rays, v_rays, first azimuth, azimuth step, first elevation, elevation step,
    full circle): a ray within the angle ``a = asin(radius / distance)`` of the sphere's centre
    has an elevation within ``a`` of the centre's and an azimuth within
    ``asin(sin a / cos elevation)`` of it (all azimuths where the cap reaches a pole).
    """
    H, V = int(g[0]), int(g[1])
    cx, cy, cz, rad = bounding_sphere(kind, p)
    rx, ry, rz = cx - ox, cy - oy, cz - oz
    dist = math.sqrt(rx * rx + ry * ry + rz * rz)
    if dist - rad > tmax:
        return
    r0, r1, c0, c1, full, w, az = 0, V - 1, 0, H - 1, True, 0.0, 0.0
    if dist > rad:
        bx = m[0, 0] * rx + m[1, 0] * ry + m[2, 0] * rz  # the centre in the body frame
        by = m[0, 1] * rx + m[1, 1] * ry + m[2, 1] * rz
        bz = m[0, 2] * rx + m[1, 2] * ry + m[2, 2] * rz
        a = math.asin(rad / dist)
        el = math.asin(min(max(bz / dist, -1.0), 1.0))
        r0, r1 = _window(el - a, el + a, g[4], g[5], V)
        if abs(el) + a < 0.5 * math.pi - 1e-9:
            w = math.asin(min(math.sin(a) / math.cos(el), 1.0))
            az = math.atan2(by, bx)
            full = False
    for shift in (-2.0 * math.pi, 0.0, 2.0 * math.pi):  # a window across ±180° wraps round
        if not full:
            c0, c1 = _window(az - w + shift, az + w + shift, g[2], g[3], H)
        elif shift != 0.0:
            continue
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                i = r * H + c
                t = ray_solid(kind, p, ox, oy, oz, dirs[i, 0], dirs[i, 1], dirs[i, 2])
                if t < row[i]:
                    row[i] = t


@njit(cache=True, error_model="numpy", parallel=True)
def _scan_kernel(solids, origin, rot, body, g, tmax, keys, steps, active, noise, out_r):
    """Cast every body-frame ray of every active environment and add the noise.

    ``g``: the grid (see :func:`_solid_into_row`); ``noise`` = (range_sigma, range_sigma_rel,
    dropout); rows of inactive environments are left as they are. The floor and the bounds
    are tested on every ray, each solid only on the rays near it.
    """
    B, R = out_r.shape
    kind, param, count, bounds, has_bounds = solids
    sigma, sigma_rel, dropout = noise[0], noise[1], noise[2]
    noisy = sigma > 0.0 or sigma_rel > 0.0
    log_keep = math.log1p(-dropout)
    for b in prange(B):
        if not active[b]:
            continue
        ox, oy, oz = origin[b, 0], origin[b, 1], origin[b, 2]
        m = rot[b]
        row = out_r[b]
        dirs = np.empty((R, 3))
        for i in range(R):
            dx, dy, dz = _direction(m, body, i)
            dirs[i, 0], dirs[i, 1], dirs[i, 2] = dx, dy, dz
            t = ray_floor(oz, dz)
            if has_bounds[b]:
                t = min(t, ray_bounds(ox, oy, oz, dx, dy, dz, bounds[b]))
            row[i] = t
        for k in range(count[b]):
            _solid_into_row(row, dirs, kind[b, k], param[b, k], ox, oy, oz, m, g, tmax)
        key = mix64(keys[b] ^ np.uint64(SALT_RANGE))
        step = steps[b]
        drop, k = R, 0
        if dropout > 0.0:
            drop = _next_dropout(-1, 0, key, step, log_keep, R)
        for i in range(R):
            t = row[i] if row[i] <= tmax else math.inf
            if i == drop:
                t = math.nan
                k += 1
                drop = _next_dropout(i, k, key, step, log_keep, R)
            elif t != math.inf and noisy:
                t = max(t + (sigma + sigma_rel * t) * normal1(key, step, i), 0.0)
            row[i] = t


@dataclasses.dataclass(frozen=True)
class RangeScan:
    """The latest scan of ``B`` drones (see the module docstring for the conventions).

    Only the ranges are stored; the hit points are computed from them when asked for.

    Attributes:
        ranges: (B, R) m, measured; +inf for no return within ``max_range``, NaN for a dropout.
        origin: (B, 3) m, world frame, where each scan was taken from.
        rotation: (B, 3, 3), the body-to-world rotation at each scan.
        step: (B,) int64, the control step each environment's scan was taken at.
        directions: (R, 3), the rays in the body frame (:func:`body_directions`).
    """

    ranges: np.ndarray
    origin: np.ndarray
    rotation: np.ndarray
    step: np.ndarray
    directions: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.ranges.shape[0]

    @property
    def valid(self) -> np.ndarray:
        """(B, R) bool: the rays with a return (a finite range)."""
        return np.isfinite(self.ranges)

    def body_points(self) -> np.ndarray:
        """(B, R, 3) m: the measured hit points in the body frame at the scan, NaN without one."""
        r = np.where(self.valid, self.ranges, np.nan)
        return r[..., None] * self.directions

    @property
    def points(self) -> np.ndarray:
        """(B, R, 3) m: the measured hit points in the world frame, NaN without one."""
        return self.origin[:, None, :] + np.einsum("bij,brj->bri", self.rotation,
                                                   self.body_points())  # fmt: skip

    def take(self, index) -> RangeScan:
        """Select environments (index array or slice)."""
        return RangeScan(self.ranges[index], self.origin[index], self.rotation[index],
                         self.step[index], self.directions)  # fmt: skip


def _batch_args(solids: Solids, origin, rotation, key, step):
    B = solids.count.shape[0]
    o = np.ascontiguousarray(origin, dtype=np.float64)
    rot = np.ascontiguousarray(rotation, dtype=np.float64)
    if o.shape != (B, 3) or rot.shape != (B, 3, 3):
        raise ValueError(f"origin must be ({B}, 3) and rotation ({B}, 3, 3): "
                         f"got {o.shape} and {rot.shape}")  # fmt: skip
    return o, rot, batch_vector(key, np.uint64, B), batch_vector(step, np.int64, B)


def _run_scan(params, solids, o, rot, keys, steps, active, ranges) -> None:
    noise = np.array([params.range_sigma, params.range_sigma_rel, params.dropout])
    threads_for(solids.count.shape[0])
    _scan_kernel(solids.arrays, o, rot, body_directions(params), _grid(params),
                 float(params.max_range), keys, steps, active, noise, ranges)  # fmt: skip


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
    ranges = np.empty((B, R))
    _run_scan(params, solids, o, rot, keys, steps, np.ones(B, dtype=np.bool_), ranges)
    return RangeScan(ranges, o.copy(), rot.copy(), steps.copy(), body_directions(params))


def scan_due(params, step, dt: float) -> np.ndarray:
    """(B,) bool: the sensor fires at control step ``step`` (the first step and then at ``rate``).

    Scan ``n`` is taken at the first control step ``k`` with ``k * dt >= n / rate``; at a rate
    of ``1 / dt`` or more, every step. ``params``: any sensor's parameters with a ``rate`` in Hz
    (:class:`RangeSensorParams`, the people detector's ``DetectorParams``).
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
    if not due.any():
        return previous
    if due.all():
        return scan(params, solids, o, rot, keys, steps)
    ranges = previous.ranges.copy()
    _run_scan(params, solids, o, rot, keys, steps, due, ranges)
    return RangeScan(ranges, np.where(due[:, None], o, previous.origin),
                     np.where(due[:, None, None], rot, previous.rotation),
                     np.where(due, steps, previous.step), previous.directions)  # fmt: skip
