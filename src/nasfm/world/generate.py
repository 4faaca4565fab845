"""Random environments of every type of SPEC §3 (thesis 4.1.4–4.1.10, 5.2.1).

Each type has one generator that draws a :class:`Layout` in a *local frame*:
the companion starts at the origin and its first goal lies along +x. The
layout is then placed in the world by a random rigid motion (a yaw about a
random origin), so world orientation, obstacle placement, goals, bots and the
drone's start relative to the companion all vary (thesis 4.1.10).

Everything is drawn from ``np.random.default_rng(SeedSequence([seed, index,
TYPE_CODES[type]]))``: the same ``(type, index, seed)`` always gives the same
:class:`~nasfm.world.spec.EnvSpec`, and the environments of one set are
independent draws. A draw that breaks a placement rule (clearance, passage
width) is discarded and drawn again from the same generator, so the result is
still a function of ``(type, index, seed)`` alone.

Placement rules, checked on every layout (:func:`_check_layout`):

- every person point (companion start, goals, bot starts and goals) lies at least
  ``CLEARANCE`` from the footprint of every obstacle that reaches below head
  height (beams and canopies at or above the person height, ``PeopleParams.height``,
  are not obstacles to people: they walk under them);
- the drone starts at least ``CLEARANCE`` from every obstacle and ``PERSON_GAP``
  (horizontally) from every person unless it is above their heads;
- people start at least ``PERSON_GAP`` apart;
- where people must pass between columns, the gap between trunk surfaces is at
  least ``PASSAGE`` (not in Collision, whose field people never enter).

Units: metres, seconds, radians; world frame z up.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..config import PeopleParams
from .geometry import point_clearance
from .spec import (
    Bot,
    Bounds,
    Canopy,
    Companion,
    Drone,
    EnvSpec,
    Meta,
    Trunk,
    Wall,
)

__all__ = [
    "CLEARANCE",
    "COMPANION_SPEED",
    "DEFAULT_COUNTS",
    "ENV_TYPE_NAMES",
    "GENERATORS",
    "PASSAGE",
    "TYPE_CODES",
    "Layout",
    "env_name",
    "generate",
    "generate_many",
]

#: Least distance from a goal or start point to an obstacle surface, m.
CLEARANCE = 0.6
#: Least gap between two trunks where people must pass, m.
PASSAGE = 1.5
#: Least horizontal distance between two people at the start, and between the
#: drone's start and a person when the drone is not above heads, m.
PERSON_GAP = 1.0
_PEOPLE = PeopleParams()  # the bodies the placement rules keep clear
#: Desired walking speed of the companion, used to size time limits, m/s (SPEC §4).
COMPANION_SPEED = 0.7
#: Decimal places kept in the files: millimetres, and 1e-4 rad for yaws.
_DIGITS = 3
_YAW_DIGITS = 4
#: How far the random origin of the world rotation lies from the local origin, m.
_ORIGIN_RANGE = 10.0
_MAX_ATTEMPTS = 200

#: Stable code of each type, mixed into its seed sequence (never renumber).
TYPE_CODES: dict[str, int] = {
    "A": 1,
    "B": 2,
    "D": 3,
    "K": 4,
    "L": 5,
    "M": 6,
    "C": 7,
    "Lab": 8,
    "Paths": 9,
    "Collision": 10,
}

#: How many environments of each type the thesis pipeline uses (SPEC §3).
DEFAULT_COUNTS: dict[str, int] = {
    "A": 80,
    "B": 80,
    "D": 80,
    "K": 100,
    "L": 130,
    "M": 20,
    "C": 20,
    "Lab": 100,
    "Paths": 60,
    "Collision": 600,
}


class _Retry(Exception):  # noqa: N818 - a control-flow signal, not an error
    """The draw broke a placement rule: draw the layout again."""


@dataclass
class Layout:
    """An environment in the local frame, before it is placed in the world.

    Attributes:
        companion: (2,) m, the companion's start (the origin for most types).
        goals: (2,) m each, in visiting order.
        drone: (3,) m, the drone's start.
        drone_velocity: (3,) m/s, the drone's start velocity.
        wait: s at each goal, or None.
        goals_hidden: goals are not shown to the expert (Lab).
        bots, walls, trunks, canopies: spec objects, in the local frame.
        bounds: ((3,), (3,)) m, the drone's box, or None; a layout with bounds is
            only translated, never rotated (bounds are axis-aligned).
        time_limit: s, or None for the schema's default.
        end_on_contact: end the episode at the drone's first contact.
        passages: check the ``PASSAGE`` rule between trunks.
    """

    companion: tuple[float, float]
    goals: list[tuple[float, float]]
    drone: tuple[float, float, float]
    drone_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wait: list[float] | None = None
    goals_hidden: bool = False
    bots: list[Bot] = field(default_factory=list)
    walls: list[Wall] = field(default_factory=list)
    trunks: list[Trunk] = field(default_factory=list)
    canopies: list[Canopy] = field(default_factory=list)
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    time_limit: float | None = None
    end_on_contact: bool = False
    passages: bool = True


# ----------------------------------------------------------------------------- small helpers


def _xy(v: np.ndarray | Sequence[float]) -> tuple[float, float]:
    return float(v[0]), float(v[1])


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _path_length(start: Sequence[float], goals: Sequence[Sequence[float]]) -> float:
    pts = np.asarray([start, *goals], dtype=float)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _obstacles(walls=(), trunks=(), canopies=()) -> SimpleNamespace:
    """The obstacle lists that :func:`~nasfm.world.geometry.point_clearance` reads."""
    return SimpleNamespace(walls=list(walls), trunks=list(trunks), canopies=list(canopies))


def _below_heads(lay: Layout) -> SimpleNamespace:
    """The obstacles of a layout that people walk into (their bottom is below head height)."""
    walls = [w for w in lay.walls if w.center[2] - w.size[2] / 2 < _PEOPLE.height]
    canopies = [c for c in lay.canopies if c.center[2] - c.radius < _PEOPLE.height]
    return _obstacles(walls, lay.trunks, canopies)


def _person_clearance(obstacles: SimpleNamespace, xy: Sequence[float]) -> float:
    """Least distance, m, from a standing person's axis point to ``obstacles``."""
    return min(
        point_clearance(obstacles, (xy[0], xy[1], z))[0]
        for z in (0.05, _PEOPLE.height / 2, _PEOPLE.height - 0.05)
    )


def _circle_gap(a: Sequence[float], ra: float, b: Sequence[float], rb: float) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1]) - ra - rb


def _check_layout(lay: Layout) -> None:
    """Raise :class:`_Retry` if the layout breaks a placement rule (see the module doc)."""
    people_obs = _below_heads(lay)
    points = [lay.companion, *lay.goals]
    points += [b.start for b in lay.bots] + [b.goal for b in lay.bots]
    if any(_person_clearance(people_obs, p) < CLEARANCE for p in points):
        raise _Retry
    all_obs = _obstacles(lay.walls, lay.trunks, lay.canopies)
    if point_clearance(all_obs, lay.drone)[0] < CLEARANCE:
        raise _Retry
    starts = [lay.companion, *(b.start for b in lay.bots)]
    for i, s in enumerate(starts):
        if any(math.dist(s, t) < PERSON_GAP for t in starts[i + 1 :]):
            raise _Retry
    if lay.drone[2] < _PEOPLE.height + CLEARANCE and any(
        math.dist(lay.drone[:2], s) < PERSON_GAP for s in starts
    ):
        raise _Retry
    if lay.passages:
        tr = lay.trunks
        for i, t in enumerate(tr):
            if any(
                _circle_gap(t.center, t.radius, u.center, u.radius) < PASSAGE for u in tr[i + 1 :]
            ):
                raise _Retry


# ----------------------------------------------------------------------------- placing in the world


@dataclass(frozen=True)
class _Frame:
    """A rigid motion of the ground plane: ``p -> R(yaw) p + offset`` (z unchanged)."""

    yaw: float
    offset: np.ndarray

    def point(self, p: Sequence[float]) -> tuple[float, ...]:
        x, y = self.vector(p[:2])
        return _rounded((x + self.offset[0], y + self.offset[1], *p[2:]))

    def vector(self, v: Sequence[float]) -> tuple[float, ...]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], *v[2:])

    def angle(self, a: float) -> float:
        return round(math.remainder(a + self.yaw, 2 * math.pi), _YAW_DIGITS) + 0.0


def _rounded(values: Sequence[float], digits: int = _DIGITS) -> tuple[float, ...]:
    return tuple(round(float(v), digits) + 0.0 for v in values)  # + 0.0: no "-0.0" in files


def _r(v: float) -> float:
    return round(float(v), _DIGITS) + 0.0


def _place(lay: Layout, frame: _Frame, meta: Meta) -> EnvSpec:
    """Move a layout into the world frame and build the validated spec."""
    companion = Companion(
        position=frame.point(lay.companion),
        goals=[frame.point(g) for g in lay.goals],
        wait=None if lay.wait is None else [round(w, 2) for w in lay.wait],
        goals_hidden=lay.goals_hidden,
    )
    extra = {}
    if lay.bounds is not None:
        lo, hi = lay.bounds
        extra["bounds"] = Bounds(min=frame.point(lo), max=frame.point(hi))
    if lay.time_limit is not None:
        extra["time_limit"] = float(math.ceil(lay.time_limit))
    return EnvSpec(
        meta=meta,
        drone=Drone(
            position=frame.point(lay.drone), velocity=_rounded(frame.vector(lay.drone_velocity))
        ),
        companion=companion,
        bots=[
            Bot(start=frame.point(b.start), goal=frame.point(b.goal), speed=_r(b.speed))
            for b in lay.bots
        ],
        walls=[
            Wall(center=frame.point(w.center), size=_rounded(w.size), yaw=frame.angle(w.yaw))
            for w in lay.walls
        ],
        trunks=[
            Trunk(center=frame.point(t.center), radius=_r(t.radius), height=_r(t.height))
            for t in lay.trunks
        ],
        canopies=[Canopy(center=frame.point(c.center), radius=_r(c.radius)) for c in lay.canopies],
        end_on_contact=lay.end_on_contact,
        **extra,
    )


def _random_frame(rng: np.random.Generator, lay: Layout) -> _Frame:
    """A random yaw about a random origin; a bounded layout is only translated.

    Axis-aligned bounds cannot turn by any angle, and the contents of a bounded
    layout are drawn uniformly inside it, so their directions vary anyway.
    """
    origin = rng.uniform(-_ORIGIN_RANGE, _ORIGIN_RANGE, 2)
    yaw = rng.uniform(-math.pi, math.pi)
    if lay.bounds is not None:
        return _Frame(0.0, origin)
    turned = _Frame(yaw, np.zeros(2)).vector(origin)
    return _Frame(yaw, origin - np.asarray(turned))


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
_FIELD_OUTER = 13.0
_FIELD_GAP = 0.3  # least gap between two columns of the field, m
_FIELD_SHADE_MARGIN = 2e-3  # rad, overlap of neighbouring shades (see _uncovered)


def _first_hits(directions: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance along each ray from the origin to the first circle it meets (inf: none).

    Args:
        directions: (k, 2) unit vectors. centers: (m, 2) m. radii: (m,) m.

    Returns:
        (k,) m. The origin must lie outside every circle.
    """
    if len(radii) == 0:
        return np.full(len(directions), np.inf)
    along = directions @ centers.T  # (k, m)
    off2 = (centers**2).sum(axis=1)[None, :] - along**2
    inside = radii[None, :] ** 2 - off2
    hit = (inside >= 0.0) & (along > 0.0)
    dist = np.where(hit, along - np.sqrt(np.where(hit, inside, 0.0)), np.inf)
    return dist.min(axis=1)


def _uncovered(centers: np.ndarray, radii: np.ndarray) -> list[tuple[float, float]]:
    """Directions from the origin that no circle shades, as angle intervals (rad, in [0, 2π)).

    Each circle shades the directions within ``asin(r / |c|)`` of its centre's,
    less ``_FIELD_SHADE_MARGIN`` so that rounding in the files cannot open a slit.
    """
    if len(radii) == 0:
        return [(0.0, 2 * math.pi)]
    dist = np.linalg.norm(centers, axis=1)
    mid = np.mod(np.arctan2(centers[:, 1], centers[:, 0]), 2 * math.pi)
    half = np.arcsin(np.clip(radii / dist, 0.0, 1.0)) - _FIELD_SHADE_MARGIN
    keep = half > 0
    starts = np.mod(mid[keep] - half[keep], 2 * math.pi)
    ends = starts + 2 * half[keep]
    order = np.argsort(starts)
    reach = max(0.0, float((ends - 2 * math.pi).max()))  # what wraps past 2π covers from 0
    gaps = []
    for s, e in zip(starts[order], ends[order], strict=True):
        if s > reach:
            gaps.append((reach, float(s)))
        reach = max(reach, float(e))
    if reach < 2 * math.pi:
        gaps.append((reach, 2 * math.pi))
    return gaps


def gen_collision(rng: np.random.Generator) -> Layout:
    """Collision: the drone at the centre of a free disc, flying straight into a column field.

    Free radius 2–4 m (to the nearest column surface); beyond it, out to 13 m,
    columns of radius 0.2–0.6 m and height 3–6 m at 0.25–0.4 per m², 0.3 m apart or
    more, then more columns in every direction from the centre that none shades,
    so that every horizontal ray from the centre meets a column. The drone flies a
    random horizontal direction at 0.2–1.5 m/s, at 0.8–2.5 m height (below every column top), and
    the episode ends on contact; time limit: time to the first column + 20 s. The
    companion walks away from the field, 40 m from it, toward a goal it cannot
    reach in that time.
    """
    free = rng.uniform(2.0, 4.0)
    area = math.pi * (_FIELD_OUTER**2 - free**2)
    n_target = int(rng.uniform(0.25, 0.4) * area)
    cap = 4 * n_target + 600  # every column the loops below can add
    centers, radii, n = np.empty((cap, 2)), np.empty(cap), 0

    def fits(c: np.ndarray, r: float) -> bool:
        if math.hypot(c[0], c[1]) - r < free - 1e-9:
            return False
        if n == 0:
            return True
        gaps = np.hypot(*(centers[:n] - c).T) - radii[:n] - r
        return bool(gaps.min() >= _FIELD_GAP)

    def add(c: np.ndarray, r: float) -> None:
        nonlocal n
        centers[n], radii[n] = c, r
        n += 1

    r = rng.uniform(0.2, 0.6)  # one column on the edge of the free disc: its radius is exact
    add((free + r) * _unit(rng.uniform(-math.pi, math.pi)), r)
    for _ in range(4 * n_target):
        if n >= n_target:
            break
        r = rng.uniform(0.2, 0.6)
        rho = math.sqrt(rng.uniform((free + r) ** 2, _FIELD_OUTER**2))
        c = rho * _unit(rng.uniform(-math.pi, math.pi))
        if fits(c, r):
            add(c, r)

    for _ in range(500):
        gaps = _uncovered(centers[:n], radii[:n])
        if not gaps:
            break
        # plug the widest gap with a column near enough to shade all of it, if one fits
        lo, hi = max(gaps, key=lambda g: g[1] - g[0])
        direction = _unit((lo + hi) / 2)
        r = rng.uniform(0.2, 0.6)
        shade = math.asin(min(1.0, r / (free + r)))  # widest angle a column of radius r shades
        half = min((hi - lo) / 2 + _FIELD_SHADE_MARGIN, shade)
        far = min(r / math.sin(half), _FIELD_OUTER - 2.0)
        for _try in range(30):
            c = rng.uniform(free + r, max(far, free + r)) * direction
            if fits(c, r):
                break
        add(c, r)  # where it fits, else (rarely) touching a neighbour
    else:
        raise _Retry

    heading = rng.uniform(-math.pi, math.pi)
    direction = _unit(heading)
    hit = _first_hits(direction[None], centers[:n], radii[:n])[0]
    speed = rng.uniform(0.2, 1.5)
    height = rng.uniform(0.8, 2.5)
    time_limit = hit / speed + 20.0
    trunks = [
        Trunk(center=_xy(c), radius=r, height=rng.uniform(3.0, 6.0))
        for c, r in zip(centers[:n], radii[:n], strict=True)
    ]
    away = _unit(rng.uniform(-math.pi, math.pi))
    start = (_FIELD_OUTER + 40.0) * away
    goal = start + (1.5 * COMPANION_SPEED * math.ceil(time_limit) + 20.0) * away
    return Layout(
        companion=_xy(start),
        goals=[_xy(goal)],
        drone=(0.0, 0.0, height),
        drone_velocity=(speed * direction[0], speed * direction[1], 0.0),
        trunks=trunks,
        time_limit=time_limit,
        end_on_contact=True,
        passages=False,
    )


#: One generator per type: ``rng -> Layout`` in the local frame (dispatch table, SPEC §3).
GENERATORS: dict[str, Callable[[np.random.Generator], Layout]] = {
    "A": gen_a,
    "B": gen_b,
    "D": gen_d,
    "K": gen_k,
    "L": gen_l,
    "M": gen_m,
    "C": gen_c,
    "Lab": gen_lab,
    "Paths": gen_paths,
    "Collision": gen_collision,
}

#: The generated types, in SPEC §3 order.
ENV_TYPE_NAMES: tuple[str, ...] = tuple(GENERATORS)


# ----------------------------------------------------------------------------- public API


def env_name(env_type: str, index: int) -> str:
    """The name of a generated environment, also its file stem: ``"K-0003"``."""
    return f"{env_type}-{index:04d}"


def generate(env_type: str, index: int, seed: int) -> EnvSpec:
    """One environment of a type: a pure function of ``(env_type, index, seed)``.

    Args:
        env_type: one of :data:`ENV_TYPE_NAMES`.
        index: ≥ 0, the environment's number within its set.
        seed: ≥ 0, the seed of the set.

    Raises:
        ValueError: an unknown type, or a negative index or seed.
    """
    try:
        gen = GENERATORS[env_type]
    except KeyError:
        known = ", ".join(ENV_TYPE_NAMES)
        raise ValueError(f"unknown environment type {env_type!r}: use one of {known}") from None
    if index < 0 or seed < 0:
        raise ValueError(f"index ({index}) and seed ({seed}) must be ≥ 0")
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, TYPE_CODES[env_type]]))
    meta = Meta(type=env_type, seed=seed, index=index, name=env_name(env_type, index))
    for _ in range(_MAX_ATTEMPTS):
        try:
            lay = gen(rng)
            _check_layout(lay)
        except _Retry:
            continue
        return _place(lay, _random_frame(rng, lay), meta)
    raise RuntimeError(f"{env_name(env_type, index)}: no valid layout in {_MAX_ATTEMPTS} draws")


def generate_many(env_type: str, count: int, seed: int, start: int = 0) -> list[EnvSpec]:
    """Environments ``start … start + count − 1`` of a type's set (see :func:`generate`)."""
    return [generate(env_type, i, seed) for i in range(start, start + count)]
