"""Environment layouts in a local frame, their checks, and placing them in the world."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ...config import PeopleParams
from ..geometry import point_clearance
from ..spec import (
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
