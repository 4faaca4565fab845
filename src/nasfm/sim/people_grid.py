"""The people's cell grid: the pairs within the people-people cut-off in linear time.

The social force of :mod:`nasfm.sim.people` pushes two people apart only while their centres
are nearer than ``PeopleParams.person_cutoff`` (beyond it the push is below
``force_tolerance``). Looping over all pairs costs ``P²`` per environment; the grid costs
``P`` times the people near each one. Per environment and step, :func:`build_grid` bins the
present (masked-in) people into square cells at least one cut-off wide over their bounding box
(a counting sort: cells row by row, people in index order within a cell);
:func:`neighbours` then lists the people within the cut-off of one person from the 3 x 3
cells around it, in increasing index, so the forces are summed in exactly the order of the
all-pairs loop and give the same bits.

The cells are widened (doubled) until there are at most ``4 n + 16`` of them for ``n`` people,
so people far apart cost no memory; a cell wider than the cut-off only adds candidates, each
checked against the cut-off. Both functions are scalar numba functions of one environment,
inlined into the parallel kernels (its scratch array is allocated per environment and step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["GRID_MIN_CELLS", "GRID_MIN_PEOPLE", "build_grid", "neighbours"]

#: Under ``neighbours="auto"`` the grid is built for at least this many people over at least
#: this many cells; else all pairs are cheaper (a branch-free distance check, ~2 ns a pair,
#: against ~250 ns a person for the grid; measured crossover: ~40 cells at any density).
GRID_MIN_PEOPLE = 48
GRID_MIN_CELLS = 49
#: Cells are at most this many per person present (plus ``_CELLS_EXTRA``).
_CELLS_PER_PERSON = 4
_CELLS_EXTRA = 16


@njit(cache=True, error_model="numpy", inline="always")
def _present(b, people_pos, people_mask):
    """How many people env b has and the bounding box of their positions (infinite where one
    of them stands at a point that is not finite)."""
    n = 0
    x0 = math.inf
    y0 = math.inf
    x1 = -math.inf
    y1 = -math.inf
    finite = True
    for p in range(people_pos.shape[1]):
        if people_mask[b, p]:
            n += 1
            x = people_pos[b, p, 0]
            y = people_pos[b, p, 1]
            finite = finite and math.isfinite(x) and math.isfinite(y)
            x0 = min(x0, x)
            y0 = min(y0, y)
            x1 = max(x1, x)
            y1 = max(y1, y)
    if not finite:
        return n, -math.inf, -math.inf, math.inf, math.inf
    return n, x0, y0, x1, y1


# not inlined: the parallel kernels' array analysis fails on its scratch
@njit(cache=True, error_model="numpy")
def build_grid(b, people_pos, people_mask, pp):
    """The cell grid of env b's people, or the all-pairs marker, as one tuple.

    ``pp``: the kernels' people tuple (``pp[11]`` the squared cut-off, ``pp[12]`` the code of
    ``PeopleParams.neighbours``: 0 auto, 1 grid, 2 all pairs; auto builds it for
    ``GRID_MIN_PEOPLE`` over ``GRID_MIN_CELLS``).

    Returns ``(on, buf, (nx, ny, P))``: ``on`` 0 for all pairs (also where nobody is, or a
    position is not finite); ``buf`` holds, for ``P`` people slots and ``nx * ny`` cells (none
    for all pairs), each person's cell, the people by cell, room for one person's neighbours
    (from ``2 P``) and where each cell begins.
    """
    P = people_pos.shape[1]
    n, x0, y0, x1, y1 = _present(b, people_pos, people_mask)
    mode = pp[12]
    wx = x1 - x0
    wy = y1 - y0
    # a margin over the cut-off, so that rounding cannot put a pair nearer than the cut-off
    # two cells apart
    w = math.sqrt(pp[11]) * (1.0 + 1e-9) + 1e-9
    on = mode != 2.0 and math.isfinite(wx) and math.isfinite(wy)
    if on:
        limit = _CELLS_PER_PERSON * n + _CELLS_EXTRA
        while (math.floor(wx / w) + 1.0) * (math.floor(wy / w) + 1.0) > limit:
            w *= 2.0
    nx = int(wx / w) + 1 if on else 0
    ny = int(wy / w) + 1 if on else 0
    if mode == 0.0 and (n < GRID_MIN_PEOPLE or nx * ny < GRID_MIN_CELLS):
        on = False
        nx = 0
        ny = 0
    ncell = nx * ny
    # one scratch array: cell of each person [0, P), people by cell [P, 2P), one person's
    # neighbours [2P, 3P), where each cell begins [3P, 3P + ncell]
    buf = np.empty(3 * P + ncell + 1, dtype=np.int64)
    S = 3 * P
    if on:
        for c in range(ncell + 1):
            buf[S + c] = 0
        for p in range(P):
            buf[p] = -1
            if people_mask[b, p]:
                ix = int((people_pos[b, p, 0] - x0) / w)
                iy = int((people_pos[b, p, 1] - y0) / w)
                buf[p] = iy * nx + ix
                buf[S + buf[p] + 1] += 1
        for c in range(ncell):
            buf[S + c + 1] += buf[S + c]
        for p in range(P):  # in index order: each cell's people stay sorted
            if buf[p] >= 0:
                buf[P + buf[S + buf[p]]] = p
                buf[S + buf[p]] += 1
        for c in range(ncell, 0, -1):
            buf[S + c] = buf[S + c - 1]
        buf[S] = 0
    return (1 if on else 0), buf, (nx, ny, P)


@njit(cache=True, error_model="numpy", inline="always")
def neighbours(b, p, people_pos, people_mask, cut2, grid):
    """How many people lie nearer than the cut-off (squared: ``cut2``) to person p of env b;
    they are written, in increasing index, to ``grid[1][2 P : 2 P + count]`` (p excluded).

    All pairs: every person is compared, without a branch (the list is compacted by
    arithmetic); the grid: the people of the 3 x 3 cells around p likewise, then sorted.
    """
    buf = grid[1]
    P = grid[2][2]
    x = people_pos[b, p, 0]
    y = people_pos[b, p, 1]
    if grid[0] == 0:
        m = 0
        for q in range(P):
            dx = x - people_pos[b, q, 0]
            dy = y - people_pos[b, q, 1]
            buf[2 * P + m] = q
            m += (q != p) & people_mask[b, q] & (dx * dx + dy * dy < cut2)
        return m
    return _from_cells(b, p, x, y, people_pos, cut2, grid)


@njit(cache=True, error_model="numpy", inline="always")
def _from_cells(b, p, x, y, people_pos, cut2, grid):
    """:func:`neighbours` from the cell grid."""
    buf = grid[1]
    nx, ny, P = grid[2][0], grid[2][1], grid[2][2]
    S = 3 * P
    ix = buf[p] % nx
    iy = buf[p] // nx
    m = 0
    for jy in range(max(iy - 1, 0), min(iy + 1, ny - 1) + 1):
        row = jy * nx
        for i in range(buf[S + row + max(ix - 1, 0)], buf[S + row + min(ix + 1, nx - 1) + 1]):
            q = buf[P + i]
            dx = x - people_pos[b, q, 0]
            dy = y - people_pos[b, q, 1]
            buf[2 * P + m] = q
            m += (q != p) & (dx * dx + dy * dy < cut2)
    for i in range(1, m):  # insertion sort: cells come row by row, the forces want index order
        q = buf[2 * P + i]
        j = i
        while j > 0 and buf[2 * P + j - 1] > q:
            buf[2 * P + j] = buf[2 * P + j - 1]
            j -= 1
        buf[2 * P + j] = q
    return m
