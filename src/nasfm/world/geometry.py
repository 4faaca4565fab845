"""One obstacle query API over the static world of a batch: nearest point, signed distance,
outward normal.

The static world of ``B`` environments is packed into :class:`Solids` (one float array of
parameters per solid, kind codes, counts, bounds); every kernel receives it as one tuple,
:attr:`Solids.arrays`, and asks it through the scalar numba functions here (per point, inside
kernels): :func:`solid_nearest`, :func:`solid_footprint` (what people walk around),
:func:`static_nearest` (solids, floor and bounds), :func:`static_within` (the same where
it is below a reach), :func:`static_clearance`,
:func:`surface_normal` and :func:`solid_gradient`. Python code asks the batched
:func:`nearest` and :func:`clearance`. The per-shape kernels live in :mod:`nasfm.world.shapes`
and are re-exported here.

Signed distance is positive outside a solid and negative inside (for the bounds: positive
inside the box the drone must stay in). World frame, metres.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from .shapes import (
    bounds_nearest,
    box_nearest,
    floor_nearest,
    nearest_box,
    nearest_sphere,
    nearest_trunk,
    point_clearance,
    sphere_nearest,
    trunk_nearest,
)

__all__ = [
    "BOX",
    "CYLINDER",
    "PARAM_WIDTH",
    "SPHERE",
    "Solids",
    "bounds_nearest",
    "box_nearest",
    "clearance",
    "env_bounds_nearest",
    "floor_nearest",
    "nearest",
    "nearest_box",
    "nearest_sphere",
    "nearest_trunk",
    "point_clearance",
    "solid_footprint",
    "solid_gradient",
    "solid_nearest",
    "solids_of",
    "sphere_nearest",
    "static_clearance",
    "static_nearest",
    "static_within",
    "trunk_beyond",
    "surface_normal",
    "trunk_nearest",
]


# ----------------------------------------------------------------------------- solids of a batch

#: Kind code of a box (a wall, yawed): param = cx, cy, cz, hx, hy, hz, cos(yaw), sin(yaw).
BOX = 0
#: Kind code of a vertical cylinder standing on the floor (a trunk): param = cx, cy, radius, height.
CYLINDER = 1
#: Kind code of a sphere (a canopy): param = cx, cy, cz, radius.
SPHERE = 2
#: Floats per solid in :attr:`Solids.param`.
PARAM_WIDTH = 8


@dataclasses.dataclass(frozen=True)
class Solids:
    """The static obstacles of ``B`` environments, packed into a few arrays.

    Environment ``b`` owns rows ``0 .. count[b] - 1`` of ``kind`` and ``param``: its walls,
    then its trunks, then its canopies, each in the order of its file; later rows are zero
    padding and never read. Kernels receive :attr:`arrays`, one tuple, and query it with
    :func:`solid_nearest`, :func:`solid_footprint`, :func:`static_nearest` and
    :func:`static_clearance`; Python code uses :func:`nearest` and :func:`clearance`.
    """

    kind: np.ndarray  # (B, N) int8, BOX / CYLINDER / SPHERE
    param: np.ndarray  # (B, N, PARAM_WIDTH) float64, m (cos/sin of a box's yaw unitless)
    count: np.ndarray  # (B,) int64, solids of each environment
    bounds: np.ndarray  # (B, 6) m, the bounds' min corner then max corner (zero without bounds)
    has_bounds: np.ndarray  # (B,) bool

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(kind, param, count, bounds, has_bounds)``: what numba kernels receive."""
        return (self.kind, self.param, self.count, self.bounds, self.has_bounds)

    @property
    def bounds_lo(self) -> np.ndarray:
        """(B, 3) m."""
        return self.bounds[:, :3]

    @property
    def bounds_hi(self) -> np.ndarray:
        """(B, 3) m."""
        return self.bounds[:, 3:]

    def take(self, index) -> Solids:
        """Select environments (index array or slice), keeping the padding."""
        return Solids(*(np.ascontiguousarray(a[index]) for a in self.arrays))

    def of(self, b: int, kind: int) -> np.ndarray:
        """(n, PARAM_WIDTH): the parameter rows of environment ``b``'s solids of one kind."""
        n = int(self.count[b])
        return self.param[b, :n][self.kind[b, :n] == kind]


def solids_of(envs) -> Solids:
    """Pack the walls, trunks, canopies and bounds of environments (``EnvSpec``-like objects)."""
    envs = list(envs)
    # cos and sin of every yaw by one numpy call over a padded array, as the simulator always did
    W = max(1, max((len(env.walls) for env in envs), default=0))
    yaw = np.zeros((len(envs), W))
    for b, env in enumerate(envs):
        yaw[b, : len(env.walls)] = [w.yaw for w in env.walls]
    cos, sin = np.cos(yaw), np.sin(yaw)
    rows = []
    for b, env in enumerate(envs):
        r = []
        for j, w in enumerate(env.walls):
            half = [v / 2 for v in w.size]
            r.append((BOX, [*w.center, *half, cos[b, j], sin[b, j]]))
        r += [(CYLINDER, [*t.center, t.radius, t.height]) for t in env.trunks]
        r += [(SPHERE, [*c.center, c.radius]) for c in env.canopies]
        rows.append(r)
    B, N = len(rows), max(1, max((len(r) for r in rows), default=0))
    kind = np.zeros((B, N), dtype=np.int8)
    param = np.zeros((B, N, PARAM_WIDTH))
    for b, r in enumerate(rows):
        for k, (code, values) in enumerate(r):
            kind[b, k] = code
            param[b, k, : len(values)] = values
    bounds = np.zeros((B, 6))
    for b, env in enumerate(envs):
        if env.bounds is not None:
            bounds[b] = (*env.bounds.min, *env.bounds.max)
    has = np.array([env.bounds is not None for env in envs], dtype=bool)
    count = np.array([len(r) for r in rows], dtype=np.int64)
    return Solids(kind, param, count, bounds, has)


@njit(cache=True, error_model="numpy", inline="always")
def solid_nearest(solids, b, k, x, y, z):
    """Nearest surface point ``(qx, qy, qz)`` and signed distance ``d`` of solid ``k`` of env ``b``.

    ``solids`` is :attr:`Solids.arrays`; ``k < count[b]``.
    """
    kind = solids[0][b, k]
    p = solids[1][b, k]
    if kind == BOX:
        return box_nearest(x, y, z, p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7])
    if kind == CYLINDER:
        return trunk_nearest(x, y, z, p[0], p[1], p[2], p[3])
    return sphere_nearest(x, y, z, p[0], p[1], p[2], p[3])


@njit(cache=True, error_model="numpy", inline="always")
def solid_footprint(solids, b, k, px, py, head):
    """Nearest point ``(qx, qy)`` and signed distance of solid ``k``'s footprint on the ground.

    What a person of height ``head`` at ``(px, py)`` walks around: a box cut at its centre
    height, a trunk's disc, a canopy's widest disc below the head. A solid whose bottom lies
    at or above ``head`` is none (people walk under it): ``d = +inf``.
    """
    kind = solids[0][b, k]
    p = solids[1][b, k]
    if kind == BOX:
        cz = p[2]
        hz = p[5]
        if cz - hz >= head:
            return 0.0, 0.0, math.inf
        qx, qy, _, d = box_nearest(px, py, cz, p[0], p[1], cz, p[3], p[4], hz, p[6], p[7])
        return qx, qy, d
    if kind == CYLINDER:
        qx, qy, _, d = trunk_nearest(px, py, 0.5 * head, p[0], p[1], p[2], 1e30)
        return qx, qy, d
    cz = p[2]
    r = p[3]
    if cz - r >= head:
        return 0.0, 0.0, math.inf
    h = min(max(cz, 0.0), head)
    rr = math.sqrt(max(r * r - (cz - h) * (cz - h), 0.0))
    qx, qy, _, d = trunk_nearest(px, py, 0.5, p[0], p[1], rr, 1e30)
    return qx, qy, d


@njit(cache=True, error_model="numpy", inline="always")
def env_bounds_nearest(solids, b, x, y, z):
    """:func:`bounds_nearest` of environment ``b``'s bounds (call only where it has bounds)."""
    q = solids[3][b]
    return bounds_nearest(x, y, z, q[0], q[1], q[2], q[3], q[4], q[5])


@njit(cache=True, error_model="numpy", inline="always")
def static_nearest(solids, b, x, y, z):
    """Nearest surface point and signed distance of env ``b``'s static world.

    The static world is the floor, the bounds (their outside is solid) and the solids.

    Returns:
        (qx, qy, qz, d): the nearest surface point (m) and the signed distance (m, < 0 inside).
    """
    bq = floor_nearest(x, y, z)
    if solids[4][b]:
        q = env_bounds_nearest(solids, b, x, y, z)
        if q[3] < bq[3]:
            bq = q
    for k in range(solids[2][b]):
        q = solid_nearest(solids, b, k, x, y, z)
        if q[3] < bq[3]:
            bq = q
    return bq


#: Slack (m) of :func:`static_within`'s skip tests, far above the rounding of a distance.
WITHIN_SLACK = 1e-9


@njit(cache=True, error_model="numpy", inline="always")
def trunk_beyond(x, y, z, cx, cy, radius, height, reach):
    """Whether a point lies more than ``reach`` (m, plus :data:`WITHIN_SLACK`) from a vertical
    cylinder on the floor along one axis, so that it cannot be nearer than ``reach``."""
    side = radius + reach + WITHIN_SLACK
    return abs(x - cx) > side or abs(y - cy) > side or z > height + reach + WITHIN_SLACK


@njit(cache=True, error_model="numpy", inline="always")
def static_within(solids, b, x, y, z, reach):
    """``static_nearest(solids, b, x, y, z)[3]`` where that is below ``reach`` (m), the same
    bits; a value at or above ``reach`` elsewhere.

    A solid whose axis-aligned bound lies more than ``reach`` away along one axis (a box's
    horizontal extent taken as ``hx + hy`` either way, whatever its yaw) cannot be nearer than
    ``reach`` and is skipped; so is every solid beyond ``reach`` of the point for a planner that
    only costs distances below it.
    """
    best = z  # the floor
    if solids[4][b]:
        best = min(best, env_bounds_nearest(solids, b, x, y, z)[3])
    far = reach + WITHIN_SLACK
    for k in range(solids[2][b]):
        kind = solids[0][b, k]
        p = solids[1][b, k]
        if kind == BOX:
            side = p[3] + p[4] + far
            if abs(x - p[0]) > side or abs(y - p[1]) > side or abs(z - p[2]) > p[5] + far:
                continue
        elif kind == CYLINDER:
            if trunk_beyond(x, y, z, p[0], p[1], p[2], p[3], reach):
                continue
        else:
            side = p[3] + far
            if abs(x - p[0]) > side or abs(y - p[1]) > side or abs(z - p[2]) > side:
                continue
        best = min(best, solid_nearest(solids, b, k, x, y, z)[3])
    return best


@njit(cache=True, error_model="numpy", inline="always")
def static_clearance(solids, b, x, y, z, vertical):
    """Smallest signed distance of env ``b``'s solids and the side faces of its bounds.

    With ``vertical`` the floor and the top and bottom faces of the bounds count too (then
    it is ``static_nearest(...)[3]``); +inf where nothing counts.
    """
    best = math.inf
    for k in range(solids[2][b]):
        best = min(best, solid_nearest(solids, b, k, x, y, z)[3])
    if solids[4][b]:
        q = solids[3][b]
        best = min(best, x - q[0], q[3] - x)
        best = min(best, y - q[1], q[4] - y)
        if vertical:
            best = min(best, z - q[2], q[5] - z)
    if vertical:
        best = min(best, z)
    return best


@njit(cache=True, error_model="numpy", inline="always")
def surface_normal(x, y, z, qx, qy, qz, d):
    """Outward unit normal at a nearest point: ``sign(d) (p - q) / |p - q|``.

    Returns:
        (nx, ny, nz, ok): ``ok`` is False where ``p`` lies on the surface (``|p - q| < 1e-12``),
        where the direction is undefined and the caller chooses (then the normal is zero).
    """
    nx = x - qx
    ny = y - qy
    nz = z - qz
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn < 1e-12:
        return 0.0, 0.0, 0.0, False
    s = 1.0 if d >= 0.0 else -1.0
    return s * nx / nn, s * ny / nn, s * nz / nn, True


@njit(cache=True, error_model="numpy")
def solid_gradient(solids, b, k, x, y, z):
    """Unit gradient of solid ``k``'s signed distance at a point, by central differences.

    The outward normal where :func:`surface_normal` has none; zero where flat.
    """
    e = 1e-6
    # one inlined solid_nearest in a loop over the six points, not six (compile time);
    # x + (-e) is x - e exactly
    gx = gy = gz = 0.0
    for axis in range(3):
        dp = 0.0
        for side in range(2):
            s = e if side == 0 else -e
            px = x + s if axis == 0 else x
            py = y + s if axis == 1 else y
            pz = z + s if axis == 2 else z
            d = solid_nearest(solids, b, k, px, py, pz)[3]
            if side == 0:
                dp = d
            elif axis == 0:
                gx = dp - d
            elif axis == 1:
                gy = dp - d
            else:
                gz = dp - d
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    if n < 1e-12:
        return 0.0, 0.0, 0.0
    return gx / n, gy / n, gz / n


@njit(cache=True, error_model="numpy")
def _nearest_loop(solids, points, out):
    for b in range(points.shape[0]):
        for i in range(points.shape[1]):
            x, y, z = points[b, i, 0], points[b, i, 1], points[b, i, 2]
            qx, qy, qz, d = static_nearest(solids, b, x, y, z)
            nx, ny, nz, ok = surface_normal(x, y, z, qx, qy, qz, d)
            out[b, i, 0], out[b, i, 1], out[b, i, 2], out[b, i, 3] = qx, qy, qz, d
            out[b, i, 4], out[b, i, 5], out[b, i, 6] = nx, ny, nz


@njit(cache=True, error_model="numpy")
def _clearance_loop(solids, points, vertical, out):
    for b in range(points.shape[0]):
        for i in range(points.shape[1]):
            x, y, z = points[b, i, 0], points[b, i, 1], points[b, i, 2]
            out[b, i] = static_clearance(solids, b, x, y, z, vertical)


def _points(solids: Solids, points) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    B = solids.count.shape[0]
    if pts.ndim != 3 or pts.shape[0] != B or pts.shape[2] != 3:
        raise ValueError(f"points must have shape ({B}, Q, 3), got {pts.shape}")
    return pts


def nearest(solids: Solids, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest surface point, signed distance and outward normal of the static world.

    The static world is the floor, the bounds and the solids (see :func:`static_nearest`).

    Args:
        solids: the obstacles of ``B`` environments.
        points: (B, Q, 3) m, world frame, ``Q`` points per environment.

    Returns:
        (nearest (B, Q, 3) m, signed distance (B, Q) m, unit normal (B, Q, 3); a zero normal
        for a point on a surface).
    """
    pts = _points(solids, points)
    out = np.empty((*pts.shape[:2], 7))
    _nearest_loop(solids.arrays, pts, out)
    return out[..., :3], out[..., 3], out[..., 4:]


def clearance(solids: Solids, points, vertical: bool = True) -> np.ndarray:
    """Smallest signed distance of points to the solids and bounds (see :func:`static_clearance`).

    Args:
        solids: the obstacles of ``B`` environments.
        points: (B, Q, 3) m, world frame.
        vertical: count the floor and the top and bottom of the bounds too.

    Returns:
        (B, Q) m, negative inside a solid or outside the bounds; +inf where nothing counts.
    """
    pts = _points(solids, points)
    out = np.empty(pts.shape[:2])
    _clearance_loop(solids.arrays, pts, bool(vertical), out)
    return out
