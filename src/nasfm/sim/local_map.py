"""A short-term local memory of the obstacle points the drone has sensed, and the solids it makes.

Each environment keeps up to ``capacity`` occupied *cells*: cubes of edge ``voxel`` on a grid in
the **odometry frame** (the frame of the drone's own position estimate, the sensed state, never
the truth). A range return seen from the body frame at pose ``(p, R)`` (the estimate then) lies
at ``R b + p`` there, and the cell that holds it is remembered by its centre. Keeping cells in
the odometry frame is the same as keeping body-frame points and moving them by the odometry's
motion: :func:`body_points` gives them in the body frame of any later estimate,
``R'ᵀ (c - p')`` (exact for a pure translation or rotation). A return is dropped where it lies
below ``ground`` (the floor, which every obstacle query has already) or beyond ``keep_range``
from the drone; a cell is forgotten ``horizon`` seconds after it was last seen or once it lies
beyond ``keep_range`` of the current estimate — so what left the field of view stays until then.
On each scan the returns are taken nearest first: a return in a held cell refreshes it; a new
cell takes a free slot, else the slot seen longest ago (never one seen in this scan); returns
left over when every slot holds this scan's cells are dropped (the farthest).

:func:`map_solids` turns the memory into the batch's obstacles (one axis-aligned box per cell,
:data:`~nasfm.world.geometry.BOX`, padded and counted as :class:`~nasfm.world.geometry.Solids`),
so every controller plans on it through the one obstacle query API unchanged.

The API takes what a ROS node has: body-frame points of a ``sensor_msgs/LaserScan`` (or a point
cloud) with the scan's stamp, and the odometry pose at that stamp (:func:`map_update`); it is
batched over environments (``B = 1`` for one drone) and pure (the memory is a new value).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit, prange
from pydantic import Field

from .._arrays import batch_vector
from .._threads import threads_for
from ..config import Frozen
from ..world.geometry import BOX, PARAM_WIDTH, Solids

__all__ = [
    "LocalMap",
    "LocalMapParams",
    "body_points",
    "map_initial",
    "map_solids",
    "map_update",
    "map_update_scan",
    "scan_points",
]


class LocalMapParams(Frozen):
    """The local memory of sensed obstacles (see the module docstring)."""

    voxel: float = Field(0.25, gt=0, le=2, description="edge of a remembered cell, m")
    capacity: int = Field(192, ge=1, le=4096, description="cells per environment, count")
    horizon: float = Field(2.0, gt=0, description="a cell not seen for longer is forgotten, s")
    keep_range: float = Field(
        5.0, gt=0, description="returns and cells farther from the drone are dropped, m"
    )
    ground: float = Field(
        0.15, ge=0, description="returns below this height (odometry frame) are the floor, m"
    )


@dataclasses.dataclass(frozen=True)
class LocalMap:
    """The remembered cells of ``B`` environments, ``M = capacity`` slots each.

    Attributes:
        cells: (B, M, 3) m, cell centres in the odometry frame (zero where not valid).
        stamp: (B, M) s, when each cell was last seen.
        valid: (B, M) bool.
    """

    cells: np.ndarray
    stamp: np.ndarray
    valid: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.cells.shape[0]

    @property
    def count(self) -> np.ndarray:
        """(B,) int64: cells held."""
        return self.valid.sum(axis=1).astype(np.int64)

    def take(self, index) -> LocalMap:
        """Select environments (index array or slice)."""
        return LocalMap(self.cells[index], self.stamp[index], self.valid[index])


def map_initial(params: LocalMapParams, batch: int) -> LocalMap:
    """An empty memory for ``batch`` environments."""
    M = params.capacity
    return LocalMap(np.zeros((batch, M, 3)), np.zeros((batch, M)), np.zeros((batch, M), bool))


@njit(cache=True, error_model="numpy", inline="always")
def _cell_hash(ix, iy, iz, mask):
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)
    return h & mask


@njit(cache=True, error_model="numpy", inline="always")
def _find(table, keys, ix, iy, iz, mask):
    """The table position of cell (ix, iy, iz), or of the empty entry where it would go."""
    h = _cell_hash(ix, iy, iz, mask)
    while table[h] >= 0:
        j = table[h]
        if keys[j, 0] == ix and keys[j, 1] == iy and keys[j, 2] == iz:
            return h
        h = (h + 1) & mask
    return h


@njit(cache=True, error_model="numpy", parallel=True)
def _update_kernel(cells, stamp, valid, ranges, dirs, pos, rot, now, fresh, f):
    """Forget, then merge each fresh environment's returns (see the module docstring).

    Return ``i`` of environment ``b`` is ``ranges[b, i] * dirs[d, i]`` in the body frame, ``d``
    = ``b`` where ``dirs`` has a row per environment, else 0 (a scan's shared rays: no (B, R, 3)
    temporary; body-frame points come as ``ranges`` of 1, exact). ``f`` = (voxel, horizon,
    keep_range, ground). Modifies cells, stamp and valid in place. One kernel: the forgetting,
    the nearest-first order, the hash of held cells and the eviction share their loops
    (splitting it would copy the memory between them).
    """
    B, M, _ = cells.shape
    R = ranges.shape[1]
    stride = 1 if dirs.shape[0] > 1 else 0  # a row of rays per environment, or one shared
    voxel, horizon, keep, ground = f[0], f[1], f[2], f[3]
    size = 1
    while size < 2 * (M + R):
        size *= 2
    mask = size - 1
    for b in prange(B):
        if not fresh[b]:
            continue
        px, py, pz = pos[b, 0], pos[b, 1], pos[b, 2]
        t = now[b]
        for j in range(M):
            if valid[b, j]:
                dx, dy, dz = cells[b, j, 0] - px, cells[b, j, 1] - py, cells[b, j, 2] - pz
                far = dx * dx + dy * dy + dz * dz > keep * keep
                if far or t - stamp[b, j] > horizon:
                    valid[b, j] = False
        table = np.full(size, -1, dtype=np.int64)
        keys = np.empty((M, 3), dtype=np.int64)
        for j in range(M):
            if valid[b, j]:
                ix = int(math.floor(cells[b, j, 0] / voxel))
                iy = int(math.floor(cells[b, j, 1] / voxel))
                iz = int(math.floor(cells[b, j, 2] / voxel))
                keys[j, 0], keys[j, 1], keys[j, 2] = ix, iy, iz
                table[_find(table, keys, ix, iy, iz, mask)] = j
        # slots by age: free ones first, then the longest unseen (stable: index order on ties)
        age = np.empty(M)
        for j in range(M):
            age[j] = -math.inf if not valid[b, j] else stamp[b, j]
        order = np.argsort(age, kind="mergesort")
        dist = np.empty(R)
        taken = np.empty(R, dtype=np.int64)
        count = 0
        m = rot[b]
        d_b = b * stride
        for i in range(R):  # the returns kept (finite, off the floor, within keep_range)
            r = ranges[b, i]
            bx, by, bz = r * dirs[d_b, i, 0], r * dirs[d_b, i, 1], r * dirs[d_b, i, 2]
            if math.isfinite(bx) and math.isfinite(by) and math.isfinite(bz):
                d = math.sqrt(bx * bx + by * by + bz * bz)
                wz = m[2, 0] * bx + m[2, 1] * by + m[2, 2] * bz + pz
                if d <= keep and wz >= ground:
                    dist[count] = d
                    taken[count] = i
                    count += 1
        nearest = np.argsort(dist[:count], kind="mergesort")  # stable: ray order on ties
        cursor = 0
        for n in range(count):
            i = taken[nearest[n]]
            r = ranges[b, i]
            bx, by, bz = r * dirs[d_b, i, 0], r * dirs[d_b, i, 1], r * dirs[d_b, i, 2]
            wx = m[0, 0] * bx + m[0, 1] * by + m[0, 2] * bz + px
            wy = m[1, 0] * bx + m[1, 1] * by + m[1, 2] * bz + py
            wz = m[2, 0] * bx + m[2, 1] * by + m[2, 2] * bz + pz
            ix = int(math.floor(wx / voxel))
            iy = int(math.floor(wy / voxel))
            iz = int(math.floor(wz / voxel))
            h = _find(table, keys, ix, iy, iz, mask)
            if table[h] >= 0:
                stamp[b, table[h]] = t
                continue
            while cursor < M and valid[b, order[cursor]] and stamp[b, order[cursor]] == t:
                cursor += 1  # a cell seen in this scan is never evicted
            if cursor == M:
                break  # every slot holds this scan's nearer cells
            j = order[cursor]
            cursor += 1
            if valid[b, j]:  # evict: take its key out of the table (rebuild its probe run)
                g = _find(table, keys, keys[j, 0], keys[j, 1], keys[j, 2], mask)
                table[g] = -1
                g = (g + 1) & mask
                while table[g] >= 0:
                    k = table[g]
                    table[g] = -1
                    table[_find(table, keys, keys[k, 0], keys[k, 1], keys[k, 2], mask)] = k
                    g = (g + 1) & mask
                h = _find(table, keys, ix, iy, iz, mask)
            keys[j, 0], keys[j, 1], keys[j, 2] = ix, iy, iz
            table[h] = j
            cells[b, j, 0] = (ix + 0.5) * voxel
            cells[b, j, 1] = (iy + 0.5) * voxel
            cells[b, j, 2] = (iz + 0.5) * voxel
            stamp[b, j] = t
            valid[b, j] = True


def map_update(
    params: LocalMapParams,
    memory: LocalMap,
    points,
    position,
    rotation,
    stamp,
    fresh=None,
) -> LocalMap:
    """The memory after a scan (pure: ``memory`` is not modified).

    What a ROS node calls on each ``sensor_msgs/LaserScan``: ``points`` are the scan's returns
    in the body frame (``range * (cos a, sin a, 0)`` per beam; NaN or inf for a beam without a
    return), ``position``/``rotation`` the odometry's pose at the scan's stamp, ``stamp`` its
    time in seconds (one clock for all calls).

    Args:
        params: the memory's settings.
        memory: the memory before.
        points: (B, R, 3) m, body frame (``RangeScan.body_points()``); non-finite: no return.
        position: (B, 3) m, the drone's estimated position (odometry frame).
        rotation: (B, 3, 3), its estimated body-to-odometry rotation.
        stamp: (B,) s, the scan's time.
        fresh: (B,) bool, the environments that scanned now (default all); the others are left
            as they are.
    """
    B = memory.batch_size
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[0] != B or pts.shape[2] != 3:
        raise ValueError(f"points ({B}, R, 3) expected: got {pts.shape}")
    ones = np.ones(pts.shape[:2])
    return _merge(params, memory, ones, pts, position, rotation, stamp, fresh)


def map_update_scan(
    params: LocalMapParams,
    memory: LocalMap,
    ranges,
    directions,
    position,
    rotation,
    stamp,
    fresh=None,
) -> LocalMap:
    """:func:`map_update` of a range scan's returns, ``range * direction`` (the points of
    :func:`scan_points`, bit for bit, without making them).

    Args:
        ranges: (B, R) m (``RangeScan.ranges``; non-finite: no return).
        directions: (R, 3) unit body-frame rays (``RangeScan.directions``).
        the others: as :func:`map_update`.
    """
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    dirs = np.ascontiguousarray(directions, dtype=np.float64)
    if r.ndim != 2 or r.shape[0] != memory.batch_size or dirs.shape != (r.shape[1], 3):
        raise ValueError(f"ranges ({memory.batch_size}, R), directions (R, 3) expected: got "
                         f"{r.shape}, {dirs.shape}")  # fmt: skip
    return _merge(params, memory, r, dirs[None], position, rotation, stamp, fresh)


def _merge(params, memory, ranges, dirs, position, rotation, stamp, fresh) -> LocalMap:
    """The memory after returns ``ranges * dirs`` (see :func:`_update_kernel`)."""
    B = memory.batch_size
    pos = np.ascontiguousarray(position, dtype=np.float64)
    rot = np.ascontiguousarray(rotation, dtype=np.float64)
    now = batch_vector(stamp, np.float64, B)
    due = np.ones(B, bool) if fresh is None else np.asarray(fresh, dtype=np.bool_)
    if pos.shape != (B, 3) or rot.shape != (B, 3, 3) or due.shape != (B,):
        raise ValueError(f"position ({B}, 3), rotation ({B}, 3, 3), fresh ({B},) expected: "
                         f"got {pos.shape}, {rot.shape}, {due.shape}")  # fmt: skip
    cells, stamps, valid = memory.cells.copy(), memory.stamp.copy(), memory.valid.copy()
    f = np.array([params.voxel, params.horizon, params.keep_range, params.ground])
    threads_for(B)
    _update_kernel(cells, stamps, valid, ranges, dirs, pos, rot, now,
                   np.ascontiguousarray(due), f)  # fmt: skip
    return LocalMap(cells, stamps, valid)


@njit(cache=True, error_model="numpy", parallel=True)
def _scan_points_kernel(ranges, dirs, fresh, out):
    B, R = ranges.shape
    for b in prange(B):
        if not fresh[b]:
            continue
        for i in range(R):
            r = ranges[b, i]
            if not math.isfinite(r):
                r = math.nan
            for a in range(3):
                out[b, i, a] = r * dirs[i, a]


def scan_points(ranges, directions, fresh) -> np.ndarray:
    """(B, R, 3) m: a range scan's returns in the body frame, ``range * direction`` (NaN without
    a return), in the environments ``fresh`` (B,) only (the others are not read: left NaN).

    Args:
        ranges: (B, R) m (``RangeScan.ranges``); directions: (R, 3) unit body-frame rays.
    """
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    out = np.full((*r.shape, 3), np.nan)
    threads_for(r.shape[0])
    _scan_points_kernel(r, np.ascontiguousarray(directions, dtype=np.float64),
                        np.ascontiguousarray(fresh, dtype=np.bool_), out)  # fmt: skip
    return out


def body_points(memory: LocalMap, position, rotation) -> np.ndarray:
    """(B, M, 3) m: the remembered cells in the body frame of the pose ``(position, rotation)``
    (``Rᵀ (c - p)``); NaN in slots not held."""
    pos = np.asarray(position, dtype=np.float64)
    rot = np.asarray(rotation, dtype=np.float64)
    rel = memory.cells - pos[:, None, :]
    body = np.einsum("bji,bmj->bmi", rot, rel)
    return np.where(memory.valid[..., None], body, np.nan)


@njit(cache=True, error_model="numpy", parallel=True)
def _boxes_kernel(cells, valid, half, out):
    """Each environment's held cells, in slot order, as box rows of ``out`` (zero beyond)."""
    B, M, _ = cells.shape
    for b in prange(B):
        n = 0
        for j in range(M):
            if valid[b, j]:
                out[b, n, 0], out[b, n, 1], out[b, n, 2] = cells[b, j, 0], cells[b, j, 1], \
                    cells[b, j, 2]  # fmt: skip
                out[b, n, 3], out[b, n, 4], out[b, n, 5] = half, half, half
                out[b, n, 6] = 1.0
                n += 1


def map_solids(params: LocalMapParams, memory: LocalMap) -> Solids:
    """The memory as the batch's obstacles: one box of edge ``voxel`` per cell, held cells
    first in slot order, padded to the fullest environment; no bounds (odometry frame)."""
    B = memory.batch_size
    count = memory.count
    N = max(1, int(count.max(initial=0)))
    param = np.zeros((B, N, PARAM_WIDTH))
    threads_for(B)
    _boxes_kernel(memory.cells, memory.valid, 0.5 * params.voxel, param)
    kind = np.full((B, N), BOX, dtype=np.int8)
    return Solids(kind, param, count, np.zeros((B, 6)), np.zeros(B, dtype=bool))
