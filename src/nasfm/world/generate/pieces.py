"""Shared pieces of the generators: paths, drone starts, crossing bots, columns, bridges."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..geometry import point_clearance
from ..spec import (
    Bot,
    Trunk,
    Wall,
)
from .layout import (
    _PEOPLE,
    CLEARANCE,
    PERSON_GAP,
    Layout,
    _below_heads,
    _obstacles,
    _person_clearance,
    _Retry,
    _unit,
    _xy,
)

# ----------------------------------------------------------------------------- shared pieces


def _random_path(rng: np.random.Generator, n_goals: int) -> list[tuple[float, float]]:
    """A walk of ``n_goals`` goals 2–5 m apart, turning up to ±90° at each goal; starts at 0, +x."""
    heading, p, goals = 0.0, np.zeros(2), []
    for i in range(n_goals):
        if i > 0:
            heading += rng.uniform(-math.pi / 2, math.pi / 2)
        p = p + rng.uniform(2.0, 5.0) * _unit(heading)
        goals.append(_xy(p))
    return goals


def _drone_near(rng: np.random.Generator) -> tuple[float, float, float]:
    """Beside the companion (at the origin, facing +x): 1–2 m to a random side, cruise height."""
    side = rng.choice([-1.0, 1.0])
    return (
        rng.uniform(-0.5, 0.5),
        float(side * rng.uniform(1.0, 2.0)),
        rng.uniform(2.0, 2.5),
    )


def _drone_far(rng: np.random.Generator) -> tuple[float, float, float]:
    """4–10 m from the companion in any direction, at 0.5–4 m height."""
    p = rng.uniform(4.0, 10.0) * _unit(rng.uniform(-math.pi, math.pi))
    return float(p[0]), float(p[1]), rng.uniform(0.5, 4.0)


def _place_drone(rng, lay: Layout, draw: Callable) -> tuple[float, float, float]:
    """Draw the drone's start until it keeps its clearances (or give up: redraw the layout)."""
    starts = [lay.companion, *(b.start for b in lay.bots)]
    obs = _obstacles(lay.walls, lay.trunks, lay.canopies)
    for _ in range(50):
        p = draw(rng)
        near_person = p[2] < _PEOPLE.height + CLEARANCE and any(
            math.dist(p[:2], s) < PERSON_GAP for s in starts
        )
        if not near_person and point_clearance(obs, p)[0] >= CLEARANCE:
            return p
    raise _Retry


def _crossing_bots(
    rng: np.random.Generator, lay: Layout, n: int, lo: float = 3.0, hi: float = 8.0
) -> list[Bot]:
    """``n`` bots whose start→goal segments cross the companion's path.

    Each bot crosses one leg of the path (start → goals) at a point 20–80 % along
    it, at 45–135° to the leg, from 3–8 m on one side to 3–8 m on the other.
    Speeds 0.5–1.2 m/s (SPEC §4).
    """
    pts = np.asarray([lay.companion, *lay.goals], dtype=float)
    people_obs = _below_heads(lay)
    keep_off = [lay.companion, *lay.goals]
    bots: list[Bot] = []
    for _ in range(n):
        for _try in range(100):
            leg = rng.integers(len(pts) - 1)
            a, b = pts[leg], pts[leg + 1]
            cross = a + rng.uniform(0.2, 0.8) * (b - a)
            leg_angle = math.atan2(*(b - a)[::-1])
            angle = (
                leg_angle + rng.uniform(math.pi / 4, 3 * math.pi / 4) + math.pi * rng.integers(2)
            )
            u = _unit(angle)
            start, goal = cross - rng.uniform(lo, hi) * u, cross + rng.uniform(lo, hi) * u
            ends = (_xy(start), _xy(goal))
            if any(math.dist(e, k) < PERSON_GAP for e in ends for k in keep_off):
                continue
            if any(math.dist(ends[0], o.start) < PERSON_GAP for o in bots):
                continue
            if any(_person_clearance(people_obs, e) < CLEARANCE for e in ends):
                continue
            bots.append(Bot(start=ends[0], goal=ends[1], speed=rng.uniform(0.5, 1.2)))
            break
        else:
            raise _Retry
    return bots


def _column(rng: np.random.Generator, x: float) -> Trunk:
    """A tall column (radius 0.3–0.8 m, height 4–8 m) blocking the straight line y = 0 at ``x``.

    Shifted to a random side by 10–75 % of (radius + person radius), so the
    companion must walk around it, sometimes on the left, sometimes on the right.
    """
    r = rng.uniform(0.3, 0.8)
    side = rng.choice([-1.0, 1.0])
    y = float(side * rng.uniform(0.1, 0.75) * (r + _PEOPLE.radius))
    return Trunk(center=(x, y), radius=r, height=rng.uniform(4.0, 8.0))


def _bridge(rng: np.random.Generator, x: float) -> tuple[Trunk, Trunk, Wall]:
    """Two columns on either side of the line y = 0 near ``x``, joined by a beam above heads.

    Clear span between the columns 3.5–6 m, column radius 0.2–0.4 m, each column's
    surface at least 1 m off the line (the companion walks straight under the beam);
    the bridge is skewed by up to ±20° from square to the line. The beam (a yawed
    wall reaching to the columns' outer surfaces) has its bottom at 2.0–2.6 m, a
    thickness of 0.3–0.6 m and a depth of 0.3–0.6 m; the columns end at its top.
    """
    span = rng.uniform(3.5, 6.0)
    rb = rng.uniform(0.2, 0.4)
    skew = rng.uniform(-math.radians(20), math.radians(20))
    axis = math.pi / 2 + skew
    u = _unit(axis)
    half = span / 2 + rb  # centre of the bridge to each column's axis
    reach = half * math.cos(skew) - rb - 1.0  # how far the centre may leave the line
    centre = np.array([x, rng.uniform(-1.0, 1.0) * max(reach, 0.0)])
    bottom = rng.uniform(2.0, 2.6)
    thick = rng.uniform(0.3, 0.6)
    top = bottom + thick
    cols = [Trunk(center=_xy(centre + s * half * u), radius=rb, height=top) for s in (-1, 1)]
    beam = Wall(
        center=(float(centre[0]), float(centre[1]), bottom + thick / 2),
        size=(2 * half + 2 * rb, rng.uniform(0.3, 0.6), thick),
        yaw=axis,
    )
    return cols[0], cols[1], beam


def _beam_circles(w: Wall) -> list[tuple[tuple[float, float], float]]:
    """Circles covering a wall's footprint (for gap checks between obstacles)."""
    r = w.size[1] / 2
    n = max(2, math.ceil(w.size[0] / r) + 1)
    u = _unit(w.yaw)
    c = np.asarray(w.center[:2])
    return [(_xy(c + s * u), r) for s in np.linspace(-w.size[0] / 2 + r, w.size[0] / 2 - r, n)]
