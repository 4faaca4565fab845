"""Rays against the one static world of a batch: the distance along a ray to its first hit.

The ray counterpart of :mod:`nasfm.world.geometry`'s nearest-point queries, over the same
packed :class:`~nasfm.world.geometry.Solids`: every primitive the generators make — boxes
(walls, bridge beams), vertical cylinders on the floor (columns, trunks, the Lab's pole),
spheres (canopies) — plus the floor ``z = 0`` and the inside faces of the bounds (the Lab's
walls and ceiling). Kernels call :func:`cast_ray` per ray (:func:`blocked` for a line of
sight), or :func:`cull` once per origin and then :func:`cast_culled` per ray (many rays from one
point); Python code calls the batched :func:`cast`. The range sensor's scan has its own loop
(:mod:`nasfm.sim.range_sensor`: each solid tested only on the rays of its grid near it).

Conventions (exact; ``tests/test_range_sensor.py`` checks them against sphere tracing of
:func:`~nasfm.world.geometry.static_nearest`):

- solids are closed sets: a ray that touches a surface tangentially (grazes a sphere or a
  cylinder, runs along a face or an edge of a box) hits it at the first touching point;
- a ray whose origin lies in a solid (on or below the floor, on or outside the bounds, on or
  inside a wall, trunk or canopy) has range 0;
- a hit farther than the largest range asked for is no hit: ``+inf``.

World frame, metres; directions are unit vectors.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._threads import threads_for
from .geometry import BOX, CYLINDER, Solids

__all__ = [
    "blocked",
    "bounding_sphere",
    "cast",
    "cast_culled",
    "cast_ray",
    "cull",
    "ray_bounds",
    "ray_box",
    "ray_cylinder",
    "ray_floor",
    "ray_solid",
    "ray_sphere",
    "sight_blocked",
]

# ----------------------------------------------------------------------------- ray vs primitive
# Each returns the distance t >= 0 along a unit ray to its first point in the closed solid
# (0 where the origin lies in it), +inf where it misses.


@njit(cache=True, error_model="numpy", inline="always")
def _slab(o, d, lo, hi, t0, t1):
    """Clip the parameter interval [t0, t1] to the slab lo <= o + t d <= hi (empty: t0 > t1)."""
    if d == 0.0:
        if o < lo or o > hi:
            return math.inf, -math.inf
        return t0, t1
    a = (lo - o) / d
    b = (hi - o) / d
    if a > b:
        a, b = b, a
    return max(t0, a), min(t1, b)


@njit(cache=True, error_model="numpy", inline="always")
def ray_box(ox, oy, oz, dx, dy, dz, p):
    """A yawed box, ``p`` = its :data:`~nasfm.world.geometry.BOX` row."""
    rx = ox - p[0]
    ry = oy - p[1]
    c = p[6]
    s = p[7]
    lx = c * rx + s * ry
    ly = -s * rx + c * ry
    ux = c * dx + s * dy
    uy = -s * dx + c * dy
    t0, t1 = _slab(lx, ux, -p[3], p[3], 0.0, math.inf)
    t0, t1 = _slab(ly, uy, -p[4], p[4], t0, t1)
    t0, t1 = _slab(oz - p[2], dz, -p[5], p[5], t0, t1)
    return t0 if t0 <= t1 else math.inf


@njit(cache=True, error_model="numpy", inline="always")
def ray_cylinder(ox, oy, oz, dx, dy, dz, p):
    """A vertical cylinder from z = 0 to its height, ``p`` = its CYLINDER row."""
    t0, t1 = _slab(oz, dz, 0.0, p[3], 0.0, math.inf)
    if t0 > t1:
        return math.inf
    rx = ox - p[0]
    ry = oy - p[1]
    r = p[2]
    c = rx * rx + ry * ry - r * r
    a = dx * dx + dy * dy
    if a == 0.0:
        return t0 if c <= 0.0 else math.inf
    b = rx * dx + ry * dy
    disc = b * b - a * c
    if disc < 0.0:
        return math.inf
    q = math.sqrt(disc)
    t0 = max(t0, (-b - q) / a)
    t1 = min(t1, (-b + q) / a)
    return t0 if t0 <= t1 else math.inf


@njit(cache=True, error_model="numpy", inline="always")
def ray_sphere(ox, oy, oz, dx, dy, dz, p):
    """A sphere, ``p`` = its SPHERE row (``dx, dy, dz`` a unit vector)."""
    rx = ox - p[0]
    ry = oy - p[1]
    rz = oz - p[2]
    c = rx * rx + ry * ry + rz * rz - p[3] * p[3]
    if c <= 0.0:
        return 0.0
    b = rx * dx + ry * dy + rz * dz
    if b >= 0.0:
        return math.inf
    disc = b * b - c
    if disc < 0.0:
        return math.inf
    return -b - math.sqrt(disc)


@njit(cache=True, error_model="numpy", inline="always")
def ray_floor(oz, dz):
    """The floor, the closed half-space z <= 0."""
    if oz <= 0.0:
        return 0.0
    if dz < 0.0:
        return -oz / dz
    return math.inf


@njit(cache=True, error_model="numpy", inline="always")
def ray_bounds(ox, oy, oz, dx, dy, dz, q):
    """The outside of the bounds (the closed complement of their open box), ``q`` = lo, hi."""
    if ox <= q[0] or ox >= q[3] or oy <= q[1] or oy >= q[4] or oz <= q[2] or oz >= q[5]:
        return 0.0
    t = math.inf
    if dx > 0.0:
        t = (q[3] - ox) / dx
    elif dx < 0.0:
        t = (q[0] - ox) / dx
    if dy > 0.0:
        t = min(t, (q[4] - oy) / dy)
    elif dy < 0.0:
        t = min(t, (q[1] - oy) / dy)
    if dz > 0.0:
        t = min(t, (q[5] - oz) / dz)
    elif dz < 0.0:
        t = min(t, (q[2] - oz) / dz)
    return t


@njit(cache=True, error_model="numpy", inline="always")
def ray_solid(kind, p, ox, oy, oz, dx, dy, dz):
    """A solid of kind ``kind`` (BOX, CYLINDER or SPHERE) with parameter row ``p``."""
    if kind == BOX:
        return ray_box(ox, oy, oz, dx, dy, dz, p)
    if kind == CYLINDER:
        return ray_cylinder(ox, oy, oz, dx, dy, dz, p)
    return ray_sphere(ox, oy, oz, dx, dy, dz, p)


@njit(cache=True, error_model="numpy", inline="always")
def bounding_sphere(kind, p):
    """(cx, cy, cz, radius) of a sphere enclosing a solid."""
    if kind == BOX:
        return p[0], p[1], p[2], math.sqrt(p[3] * p[3] + p[4] * p[4] + p[5] * p[5])
    if kind == CYLINDER:
        h = 0.5 * p[3]
        return p[0], p[1], h, math.sqrt(p[2] * p[2] + h * h)
    return p[0], p[1], p[2], p[3]


@njit(cache=True, error_model="numpy", inline="always")
def cast_ray(solids, b, ox, oy, oz, dx, dy, dz, tmax):
    """The range of one ray in environment ``b``'s static world (for kernels).

    Args:
        solids: :attr:`~nasfm.world.geometry.Solids.arrays`.
        b: the environment.
        ox, oy, oz: m, the origin, world frame.
        dx, dy, dz: a unit direction, world frame.
        tmax: m, the largest range that counts.

    Returns:
        m, the distance to the first hit (0 from inside a solid), +inf beyond ``tmax``.
    """
    kind, param, count, bounds, has_bounds = solids
    t = ray_floor(oz, dz)
    if has_bounds[b]:
        t = min(t, ray_bounds(ox, oy, oz, dx, dy, dz, bounds[b]))
    for k in range(count[b]):
        t = min(t, ray_solid(kind[b, k], param[b, k], ox, oy, oz, dx, dy, dz))
    return t if t <= tmax else math.inf


@njit(cache=True, error_model="numpy", inline="always")
def _misses_sphere(cx, cy, cz, r, ox, oy, oz, dx, dy, dz, tmax):
    """True where the ray's first ``tmax`` m surely miss the sphere (a cheap rejection)."""
    rx, ry, rz = cx - ox, cy - oy, cz - oz
    tca = rx * dx + ry * dy + rz * dz
    d2 = rx * rx + ry * ry + rz * rz
    if d2 <= r * r:
        return False
    if tca < 0.0:
        return True
    h2 = r * r - (d2 - tca * tca)
    return h2 < 0.0 or tca - math.sqrt(h2) > tmax


@njit(cache=True, error_model="numpy", inline="always")
def blocked(solids, b, ox, oy, oz, dx, dy, dz, tmax):
    """Whether anything of env ``b``'s static world lies on the ray before ``tmax`` (for kernels).

    The same as ``cast_ray(...) < tmax``, stopping at the first solid found (line of sight).
    """
    kind, param, count, bounds, has_bounds = solids
    if ray_floor(oz, dz) < tmax:
        return True
    if has_bounds[b] and ray_bounds(ox, oy, oz, dx, dy, dz, bounds[b]) < tmax:
        return True
    for k in range(count[b]):
        cx, cy, cz, r = bounding_sphere(kind[b, k], param[b, k])
        if _misses_sphere(cx, cy, cz, r, ox, oy, oz, dx, dy, dz, tmax):
            continue
        if ray_solid(kind[b, k], param[b, k], ox, oy, oz, dx, dy, dz) < tmax:
            return True
    return False


@njit(cache=True, error_model="numpy")
def sight_blocked(solids, b, ox, oy, oz, dx, dy, dz, tmax):
    """:func:`blocked` compiled on its own and called, for a kernel that casts a few rays per
    environment (the people detector's lines of sight): inlining the ray caster cost that
    kernel most of its compile time, a call per ray costs nothing measurable beside it."""
    return blocked(solids, b, ox, oy, oz, dx, dy, dz, tmax)


# ----------------------------------------------------------------------------- batched casting


@njit(cache=True, error_model="numpy", inline="always")
def cull(solids, b, ox, oy, oz, tmax, cand, sph):
    """Collect the solids of env ``b`` whose bounding sphere comes within ``tmax`` of the origin.

    Fills ``cand[:n]`` (solid indices) and ``sph[:n]`` (their bounding spheres, with a last
    column 1.0 where the origin lies inside one); returns ``n``.
    """
    kind, param, count = solids[0], solids[1], solids[2]
    n = 0
    for k in range(count[b]):
        cx, cy, cz, r = bounding_sphere(kind[b, k], param[b, k])
        rx, ry, rz = cx - ox, cy - oy, cz - oz
        dist2 = rx * rx + ry * ry + rz * rz
        if math.sqrt(dist2) - r > tmax:
            continue
        cand[n] = k
        sph[n, 0], sph[n, 1], sph[n, 2], sph[n, 3] = rx, ry, rz, r * r
        sph[n, 4] = 1.0 if dist2 <= r * r else 0.0
        n += 1
    return n


@njit(cache=True, error_model="numpy", inline="always")
def cast_culled(solids, b, ox, oy, oz, dx, dy, dz, tmax, cand, sph, n):
    """:func:`cast_ray` over the candidates of :func:`cull`, skipping solids the ray misses."""
    kind, param, bounds, has_bounds = solids[0], solids[1], solids[3], solids[4]
    t = ray_floor(oz, dz)
    if has_bounds[b]:
        t = min(t, ray_bounds(ox, oy, oz, dx, dy, dz, bounds[b]))
    for j in range(n):
        if sph[j, 4] == 0.0:  # the origin outside the bounding sphere: a cheap miss test first
            tca = sph[j, 0] * dx + sph[j, 1] * dy + sph[j, 2] * dz
            if tca < 0.0:
                continue
            h2 = sph[j, 3] - (sph[j, 0] ** 2 + sph[j, 1] ** 2 + sph[j, 2] ** 2 - tca * tca)
            if h2 < 0.0 or tca - math.sqrt(h2) >= t:
                continue
        k = cand[j]
        t = min(t, ray_solid(kind[b, k], param[b, k], ox, oy, oz, dx, dy, dz))
    return t if t <= tmax else math.inf


@njit(cache=True, error_model="numpy", parallel=True)
def _cast_kernel(solids, origin, dirs, tmax, out):
    """out[b, i]: the range of ray ``dirs[b, i]`` (world frame) from ``origin[b]``."""
    B, R = out.shape
    N = solids[1].shape[1]
    for b in prange(B):
        cand = np.empty(N, dtype=np.int64)
        sph = np.empty((N, 5))
        ox, oy, oz = origin[b, 0], origin[b, 1], origin[b, 2]
        n = cull(solids, b, ox, oy, oz, tmax, cand, sph)
        for i in range(R):
            out[b, i] = cast_culled(
                solids, b, ox, oy, oz, dirs[b, i, 0], dirs[b, i, 1], dirs[b, i, 2],
                tmax, cand, sph, n,
            )  # fmt: skip


def cast(solids: Solids, origin, directions, max_range: float = math.inf) -> np.ndarray:
    """Exact ranges of arbitrary rays (no noise, no dropouts).

    Args:
        solids: the static world of ``B`` environments.
        origin: (B, 3) m, world frame, one origin per environment.
        directions: (B, R, 3) world frame, normalised here.
        max_range: m, hits farther than this are no return.

    Returns:
        (B, R) m: the distance to the first hit, 0 from inside a solid, +inf for no return.
    """
    o = np.ascontiguousarray(origin, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = np.ascontiguousarray(d / np.linalg.norm(d, axis=-1, keepdims=True))
    B = solids.count.shape[0]
    if o.shape != (B, 3) or d.ndim != 3 or d.shape[0] != B or d.shape[2] != 3:
        raise ValueError(f"origin must be ({B}, 3) and directions ({B}, R, 3): "
                         f"got {o.shape} and {d.shape}")  # fmt: skip
    out = np.empty(d.shape[:2])
    threads_for(B)
    _cast_kernel(solids.arrays, o, d, float(max_range), out)
    return out
