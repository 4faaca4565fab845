"""The generators of the thesis's environment types A, B, D, K, L, M, C, Lab and Paths."""

from __future__ import annotations

import math

import numpy as np

from ..spec import (
    Canopy,
    Trunk,
    Wall,
)
from .layout import (
    CLEARANCE,
    COMPANION_SPEED,
    PASSAGE,
    Layout,
    _circle_gap,
    _obstacles,
    _path_length,
    _person_clearance,
    _Retry,
)
from .pieces import (
    _beam_circles,
    _bridge,
    _column,
    _crossing_bots,
    _drone_far,
    _drone_near,
    _place_drone,
    _random_path,
)

# ----------------------------------------------------------------------------- the generators


def gen_a(rng: np.random.Generator) -> Layout:
    """A: 5 goals 2–5 m apart on a random path; drone 1–2 m beside the companion at 2–2.5 m."""
    return Layout(companion=(0.0, 0.0), goals=_random_path(rng, 5), drone=_drone_near(rng))


def gen_b(rng: np.random.Generator) -> Layout:
    """B: 3 goals as in A; drone 4–10 m away in any direction, at 0.5–4 m."""
    return Layout(companion=(0.0, 0.0), goals=_random_path(rng, 3), drone=_drone_far(rng))


def gen_d(rng: np.random.Generator) -> Layout:
    """D: 5 goals as in A, 4–6 bots (0.5–1.2 m/s) crossing the path; drone start as in B."""
    lay = Layout(companion=(0.0, 0.0), goals=_random_path(rng, 5), drone=(0.0, 0.0, 0.0))
    lay.bots = _crossing_bots(rng, lay, int(rng.integers(4, 7)))
    lay.drone = _place_drone(rng, lay, _drone_far)
    return lay


def gen_k(rng: np.random.Generator) -> Layout:
    """K: 1 goal 10–16 m ahead; one column 40–60 % of the way, blocking the straight line."""
    dist = rng.uniform(10.0, 16.0)
    lay = Layout(companion=(0.0, 0.0), goals=[(dist, 0.0)], drone=(0.0, 0.0, 0.0))
    lay.trunks = [_column(rng, dist * rng.uniform(0.4, 0.6))]
    lay.drone = _place_drone(rng, lay, _drone_near)
    return lay


def gen_l(rng: np.random.Generator) -> Layout:
    """L: K with the goal 12–18 m ahead and a bridge 3–5 m ahead, ≥ 3.5 m before the column."""
    dist = rng.uniform(12.0, 18.0)
    x_bridge = rng.uniform(3.0, 5.0)
    lay = Layout(companion=(0.0, 0.0), goals=[(dist, 0.0)], drone=(0.0, 0.0, 0.0))
    left, right, beam = _bridge(rng, x_bridge)
    column = _column(rng, rng.uniform(x_bridge + 3.5, dist - 3.0))
    lay.trunks = [column, left, right]
    lay.walls = [beam]
    lay.drone = _place_drone(rng, lay, _drone_near)
    return lay


def gen_m(rng: np.random.Generator) -> Layout:
    """M (test only): 3–6 obstacles near the line to 1 goal 15–20 m ahead.

    A random mix of columns (as in K: each blocks the straight line) and bridges
    (as in L: the line passes under the beam), at least one of each, centred
    2.5 m or more along the line from the start and the goal. Their columns keep
    1 m from the start and the goal, and every obstacle keeps ``PASSAGE`` from
    every other (beams included), so people can always pass.
    """
    dist = rng.uniform(15.0, 20.0)
    n = int(rng.integers(3, 7))
    n_bridges = int(rng.integers(1, n))
    kinds = rng.permutation(["bridge"] * n_bridges + ["column"] * (n - n_bridges))
    lay = Layout(companion=(0.0, 0.0), goals=[(dist, 0.0)], drone=(0.0, 0.0, 0.0))
    placed: list[tuple[tuple[float, float], float]] = []  # footprint circles so far
    for kind in kinds:
        for _try in range(100):
            x = rng.uniform(2.5, dist - 2.5)
            if kind == "column":
                parts = [_column(rng, x)]
                walls: list[Wall] = []
            else:
                *parts, beam = _bridge(rng, x)
                walls = [beam]
            circles = [(t.center, t.radius) for t in parts]
            circles += [c for w in walls for c in _beam_circles(w)]
            if any(_circle_gap(c, r, p, q) < PASSAGE for c, r in circles for p, q in placed) or any(
                _circle_gap(t.center, t.radius, e, 0.0) < 1.0
                for t in parts
                for e in ((0, 0), (dist, 0))
            ):
                continue
            placed += circles
            lay.trunks += parts
            lay.walls += walls
            break
        else:
            raise _Retry
    lay.drone = _place_drone(rng, lay, _drone_near)
    return lay


def _tree(rng: np.random.Generator, xy: tuple[float, float]) -> tuple[Trunk, Canopy]:
    """A trunk (radius 0.15–0.4 m, height 2–3.5 m) under a canopy (radius 0.8–2 m).

    The canopy's centre sits above the trunk's top and the top inside the canopy;
    its bottom is at 1.9 m or higher, so people walk under it.
    """
    r = rng.uniform(0.15, 0.4)
    h = rng.uniform(2.0, 3.5)
    rc = rng.uniform(0.8, 2.0)
    zc = rng.uniform(max(h, 1.9 + rc), h + rc - 0.1)
    return Trunk(center=xy, radius=r, height=h), Canopy(center=(*xy, zc), radius=rc)


def gen_c(rng: np.random.Generator) -> Layout:
    """C (test only): 1 goal 15–20 m ahead, 5–12 trees within 4.5 m of the line, 4–6 bots.

    Trunks keep ``PASSAGE`` between each other and 1 m from the start and the goal;
    bots cross the companion's line as in D.
    """
    dist = rng.uniform(15.0, 20.0)
    lay = Layout(companion=(0.0, 0.0), goals=[(dist, 0.0)], drone=(0.0, 0.0, 0.0))
    for _ in range(int(rng.integers(5, 13))):
        for _try in range(100):
            xy = (rng.uniform(1.0, dist + 1.0), rng.uniform(-4.5, 4.5))
            trunk, canopy = _tree(rng, xy)
            if any(
                _circle_gap(xy, trunk.radius, t.center, t.radius) < PASSAGE for t in lay.trunks
            ) or any(_circle_gap(xy, trunk.radius, e, 0.0) < 1.0 for e in ((0, 0), (dist, 0))):
                continue
            lay.trunks.append(trunk)
            lay.canopies.append(canopy)
            break
        else:
            raise _Retry
    lay.bots = _crossing_bots(rng, lay, int(rng.integers(4, 7)))
    lay.drone = _place_drone(rng, lay, _drone_near)
    return lay


#: Lab room (thesis 4.1.9): 5 × 5 × 2.5 m, the companion and goals 0.7 m or more from its walls.
LAB_SIZE = (5.0, 5.0, 2.5)
_LAB_MARGIN = 0.7


def gen_lab(rng: np.random.Generator) -> Layout:
    """Lab: a 5 × 5 × 2.5 m room, 6 hidden goals, one thin floor-to-ceiling pole.

    The pole (radius 0.05–0.15 m) leaves ``PASSAGE`` to every wall. The companion
    starts and its goals lie ≥ 0.7 m from the walls and ≥ 1.5 m from the previous
    point; it stands still 2–8 s at each goal. The drone starts anywhere in the
    room ≥ 0.5 m from the walls, at 0.8–2 m height. Time limit: waits + twice
    the walking time + 30 s, in whole tens of seconds.
    """
    sx, sy, sz = LAB_SIZE
    r = rng.uniform(0.05, 0.15)
    pole = Trunk(
        center=(
            rng.uniform(PASSAGE + r, sx - PASSAGE - r),
            rng.uniform(PASSAGE + r, sy - PASSAGE - r),
        ),
        radius=r,
        height=sz,
    )
    obs = _obstacles(trunks=[pole])

    def free_point(prev: tuple[float, float] | None) -> tuple[float, float]:
        for _ in range(100):
            p = (
                rng.uniform(_LAB_MARGIN, sx - _LAB_MARGIN),
                rng.uniform(_LAB_MARGIN, sy - _LAB_MARGIN),
            )
            if _person_clearance(obs, p) >= CLEARANCE and (
                prev is None or math.dist(p, prev) >= 1.5
            ):
                return p
        raise _Retry

    start = free_point(None)
    goals: list[tuple[float, float]] = []
    for _ in range(6):
        goals.append(free_point(goals[-1] if goals else start))
    wait = [rng.uniform(2.0, 8.0) for _ in goals]
    walk = 2 * _path_length(start, goals) / COMPANION_SPEED
    lay = Layout(
        companion=start,
        goals=goals,
        drone=(0.0, 0.0, 0.0),
        wait=wait,
        goals_hidden=True,
        trunks=[pole],
        bounds=((0.0, 0.0, 0.0), LAB_SIZE),
        time_limit=10 * math.ceil((sum(wait) + walk + 30) / 10),
    )
    lay.drone = _place_drone(
        rng,
        lay,
        lambda g: (g.uniform(0.5, sx - 0.5), g.uniform(0.5, sy - 0.5), g.uniform(0.8, 2.0)),
    )
    return lay


def gen_paths(rng: np.random.Generator) -> Layout:
    """Paths: the companion alone on an A path; the drone parked 2 m to its side at 2 m."""
    side = float(rng.choice([-1.0, 1.0]))
    return Layout(companion=(0.0, 0.0), goals=_random_path(rng, 5), drone=(0.0, 2.0 * side, 2.0))


#: Collision field (thesis 5.2.1): columns fill the ring from the free radius out to this, m.
