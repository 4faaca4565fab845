"""The obstacles' geometry for the replays: triangle meshes and box footprints (numpy).

A mesh (the 3-D page) is ``(vertices (n, 3), triangles (m, 3))``, the triangles indexing
the vertices: boxes, cylinders, spheres; :func:`merge` joins several into one. A footprint
(the top-down figure) is a box's corners on the ground. World frame, z up, metres.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["box_mesh", "cylinder_mesh", "footprint", "merge", "sphere_mesh"]


def box_mesh(center, size, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of a box yawed about z."""
    bits = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=np.float64)
    local = (bits - 0.5) * np.asarray(size, dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    world = np.column_stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]]
    )
    quads = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    tris = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return world + np.asarray(center, dtype=np.float64), np.array(tris)


def footprint(center, size, yaw: float) -> np.ndarray:
    """Corners (4, 2) of a yawed box's footprint on the ground (the top of :func:`box_mesh`)."""
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center[:2], dtype=np.float64)


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Triangles of a (rows, cols) vertex grid that wraps around in the column direction."""
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a = i * cols + j
    b = i * cols + (j + 1) % cols
    c = (i + 1) * cols + (j + 1) % cols
    d = (i + 1) * cols + j
    return np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )


def cylinder_mesh(center, radius: float, height: float, n: int = 24):
    """A vertical cylinder on the floor, with a top cap: vertices (2n+1, 3), triangles."""
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.column_stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)])
    bottom = np.column_stack([ring, np.zeros(n)])
    top = np.column_stack([ring, np.full(n, height)])
    verts = np.concatenate([bottom, top, [[center[0], center[1], height]]])
    k = np.arange(n)
    cap = np.column_stack([np.full(n, 2 * n), n + k, n + (k + 1) % n])
    return verts, np.concatenate([_grid_triangles(2, n), cap])


def sphere_mesh(center, radius: float, n_lat: int = 12, n_lon: int = 24):
    """A UV sphere: vertices ((n_lat+1) n_lon, 3), triangles."""
    theta = np.linspace(0.0, math.pi, n_lat + 1)[:, None]
    phi = np.linspace(0.0, 2 * math.pi, n_lon, endpoint=False)[None, :]
    xyz = np.stack(
        [
            np.sin(theta) * np.cos(phi),
            np.sin(theta) * np.sin(phi),
            np.cos(theta) * np.ones_like(phi),
        ],
        axis=-1,
    ).reshape(-1, 3)
    return radius * xyz + np.asarray(center, dtype=np.float64), _grid_triangles(n_lat + 1, n_lon)


def merge(meshes) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of several: the vertices stacked, the triangles re-indexed."""
    verts, tris, offset = [], [], 0
    for v, t in meshes:
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    return np.concatenate(verts), np.concatenate(tris)
