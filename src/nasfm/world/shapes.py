"""Nearest points and signed distances of single shapes (the kernels under :mod:`geometry`).

Every shape has a scalar kernel compiled with numba (inlined into the simulator's and the
controllers' kernels through :mod:`nasfm.world.geometry`) and a batched numpy-facing wrapper
that broadcasts its arguments. Signed distance is positive outside the solid and negative
inside; the nearest point is on the surface.

Shapes (SPEC §2), all in the world frame, metres:

- box: centre ``c (3)``, half extents ``h (3)``, yaw ``psi`` about z;
- trunk: vertical cylinder standing on z = 0, ``centre (2)``, ``radius``, ``height``;
- sphere: ``centre (3)``, ``radius``;
- floor: the plane z = 0 (the solid is z < 0);
- bounds: an axis-aligned box the drone must stay *inside* (the solid is the outside).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "bounds_nearest",
    "box_nearest",
    "floor_nearest",
    "nearest_box",
    "nearest_sphere",
    "nearest_trunk",
    "point_clearance",
    "sphere_nearest",
    "trunk_nearest",
]


# ----------------------------------------------------------------------------- scalar kernels


@njit(cache=True, error_model="numpy", inline="always")
def box_nearest(px, py, pz, cx, cy, cz, hx, hy, hz, cos_yaw, sin_yaw):
    """Nearest surface point of a yawed box and the signed distance to it.

    Returns:
        (qx, qy, qz, d): surface point (m) and signed distance (m, < 0 inside).
    """
    dx = px - cx
    dy = py - cy
    lx = cos_yaw * dx + sin_yaw * dy
    ly = -sin_yaw * dx + cos_yaw * dy
    lz = pz - cz
    ox = abs(lx) - hx
    oy = abs(ly) - hy
    oz = abs(lz) - hz
    if ox > 0.0 or oy > 0.0 or oz > 0.0:
        qx = min(max(lx, -hx), hx)
        qy = min(max(ly, -hy), hy)
        qz = min(max(lz, -hz), hz)
        d = math.sqrt((lx - qx) ** 2 + (ly - qy) ** 2 + (lz - qz) ** 2)
    else:
        # inside: the nearest face is the one with the largest (least negative) offset
        qx, qy, qz = lx, ly, lz
        if ox >= oy and ox >= oz:
            qx = hx if lx >= 0.0 else -hx
            d = ox
        elif oy >= oz:
            qy = hy if ly >= 0.0 else -hy
            d = oy
        else:
            qz = hz if lz >= 0.0 else -hz
            d = oz
    wx = cx + cos_yaw * qx - sin_yaw * qy
    wy = cy + sin_yaw * qx + cos_yaw * qy
    return wx, wy, cz + qz, d


@njit(cache=True, error_model="numpy", inline="always")
def trunk_nearest(px, py, pz, cx, cy, radius, height):
    """Nearest surface point of a vertical cylinder on the floor, and the signed distance."""
    dx = px - cx
    dy = py - cy
    rho = math.sqrt(dx * dx + dy * dy)
    if rho > 0.0:
        ux = dx / rho
        uy = dy / rho
    else:
        ux = 1.0
        uy = 0.0
    orad = rho - radius
    otop = pz - height
    obot = -pz
    if orad > 0.0 or otop > 0.0 or obot > 0.0:
        r = min(rho, radius)
        z = min(max(pz, 0.0), height)
        qx = cx + ux * r
        qy = cy + uy * r
        d = math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - z) ** 2)
        return qx, qy, z, d
    if orad >= otop and orad >= obot:
        return cx + ux * radius, cy + uy * radius, pz, orad
    if otop >= obot:
        return px, py, height, otop
    return px, py, 0.0, obot


@njit(cache=True, error_model="numpy", inline="always")
def sphere_nearest(px, py, pz, cx, cy, cz, radius):
    """Nearest surface point of a sphere, and the signed distance."""
    dx = px - cx
    dy = py - cy
    dz = pz - cz
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n > 0.0:
        s = radius / n
        return cx + dx * s, cy + dy * s, cz + dz * s, n - radius
    return cx, cy, cz + radius, -radius


@njit(cache=True, error_model="numpy", inline="always")
def floor_nearest(px, py, pz):
    """Nearest point of the floor plane z = 0, and the signed height above it."""
    return px, py, 0.0, pz


@njit(cache=True, error_model="numpy", inline="always")
def bounds_nearest(px, py, pz, lox, loy, loz, hix, hiy, hiz):
    """Nearest face point of the bounds and the signed clearance (> 0 inside the bounds)."""
    best = px - lox
    qx, qy, qz = lox, py, pz
    v = hix - px
    if v < best:
        best, qx, qy, qz = v, hix, py, pz
    v = py - loy
    if v < best:
        best, qx, qy, qz = v, px, loy, pz
    v = hiy - py
    if v < best:
        best, qx, qy, qz = v, px, hiy, pz
    v = pz - loz
    if v < best:
        best, qx, qy, qz = v, px, py, loz
    v = hiz - pz
    if v < best:
        best, qx, qy, qz = v, px, py, hiz
    return qx, qy, qz, best


# ----------------------------------------------------------------------------- batched wrappers


def _flat(*arrays):
    bc = np.broadcast_arrays(*[np.asarray(a, dtype=np.float64) for a in arrays])
    shape = bc[0].shape
    return shape, [np.ascontiguousarray(a).reshape(-1) for a in bc]


@njit(cache=True, error_model="numpy")
def _box_loop(px, py, pz, cx, cy, cz, hx, hy, hz, yaw, out):
    for i in range(px.shape[0]):
        c = math.cos(yaw[i])
        s = math.sin(yaw[i])
        q = box_nearest(px[i], py[i], pz[i], cx[i], cy[i], cz[i], hx[i], hy[i], hz[i], c, s)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q


@njit(cache=True, error_model="numpy")
def _trunk_loop(px, py, pz, cx, cy, r, h, out):
    for i in range(px.shape[0]):
        q = trunk_nearest(px[i], py[i], pz[i], cx[i], cy[i], r[i], h[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q


@njit(cache=True, error_model="numpy")
def _sphere_loop(px, py, pz, cx, cy, cz, r, out):
    for i in range(px.shape[0]):
        q = sphere_nearest(px[i], py[i], pz[i], cx[i], cy[i], cz[i], r[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q


def _run(loop, shape, flat):
    out = np.empty((flat[0].shape[0], 4))
    loop(*flat, out)
    out = out.reshape(*shape, 4)
    return out[..., :3], out[..., 3]


def nearest_box(points, center, half_size, yaw):
    """Nearest surface points of yawed boxes.

    Args:
        points: (..., 3) m.
        center: (..., 3) m, box centres (broadcast against ``points``).
        half_size: (..., 3) m, half extents along the box axes.
        yaw: (...) rad, rotation about z.

    Returns:
        (nearest (..., 3) m, signed distance (...) m, negative inside).
    """
    p, c, h = (np.asarray(a, dtype=np.float64) for a in (points, center, half_size))
    shape, flat = _flat(
        p[..., 0], p[..., 1], p[..., 2], c[..., 0], c[..., 1], c[..., 2],
        h[..., 0], h[..., 1], h[..., 2], yaw,
    )  # fmt: skip
    return _run(_box_loop, shape, flat)


def nearest_trunk(points, center, radius, height):
    """Nearest surface points of vertical cylinders standing on the floor.

    Args:
        points: (..., 3) m.
        center: (..., 2) m, axis position on the ground.
        radius, height: (...) m.
    """
    p, c = np.asarray(points, dtype=np.float64), np.asarray(center, dtype=np.float64)
    shape, flat = _flat(p[..., 0], p[..., 1], p[..., 2], c[..., 0], c[..., 1], radius, height)
    return _run(_trunk_loop, shape, flat)


def nearest_sphere(points, center, radius):
    """Nearest surface points of spheres.

    Args:
        points: (..., 3) m; center: (..., 3) m; radius: (...) m.
    """
    p, c = np.asarray(points, dtype=np.float64), np.asarray(center, dtype=np.float64)
    shape, flat = _flat(p[..., 0], p[..., 1], p[..., 2], c[..., 0], c[..., 1], c[..., 2], radius)
    return _run(_sphere_loop, shape, flat)


def point_clearance(env, point) -> tuple[float, str]:
    """Smallest signed distance from a point to the static obstacles of an environment.

    The floor and bounds are not counted here (a point on the ground is fine).

    Args:
        env: an :class:`~nasfm.world.spec.EnvSpec`.
        point: (3,) m.

    Returns:
        (clearance m, a description of the nearest obstacle such as ``"walls[2]"``).
    """
    px, py, pz = (float(v) for v in point)
    best, what = math.inf, "nothing"
    for i, w in enumerate(env.walls):
        c, s = math.cos(w.yaw), math.sin(w.yaw)
        h = [v / 2 for v in w.size]
        d = box_nearest(px, py, pz, *w.center, *h, c, s)[3]
        if d < best:
            best, what = d, f"walls[{i}]"
    for i, t in enumerate(env.trunks):
        d = trunk_nearest(px, py, pz, *t.center, t.radius, t.height)[3]
        if d < best:
            best, what = d, f"trunks[{i}]"
    for i, s in enumerate(env.canopies):
        d = sphere_nearest(px, py, pz, *s.center, s.radius)[3]
        if d < best:
            best, what = d, f"canopies[{i}]"
    return best, what
