"""Environment files: the schema of one environment, YAML load/save and validation.

An environment is a YAML file a user can write by hand (SPEC §2). Coordinates are
metres in the world frame (x, y on the ground, z up). Every field is checked on
load; a bad file raises :class:`EnvFileError` whose message names the file, the
field path and the reason, and nothing is half-loaded.

Example (a K-type environment)::

    meta: {type: K, seed: 0, index: 3}
    drone: {position: [0.0, -1.5, 2.2]}
    companion:
      position: [0.0, 0.0]
      goals: [[12.0, 0.5]]
    trunks:
      - {center: [6.0, 0.4], radius: 0.5, height: 6.0}
"""

from __future__ import annotations

import enum
import math
import os
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import AfterValidator, Field, model_validator

from ..config import SENSING_NAMES, FlightName, Frozen, PeopleParams, WindMode
from ..io_utils import atomic_write_text
from ..loaders import InputError, load_yaml, read_text, validate
from .geometry import point_clearance
from .walks import goals_off_walk, impossible_step

__all__ = [
    "Bounds",
    "Bot",
    "Canopy",
    "Companion",
    "Drone",
    "EnvFileError",
    "EnvSpec",
    "FlightBlock",
    "MAX_BOTS",
    "MAX_COORD",
    "MAX_DRONE_SPEED",
    "MAX_FILE_BYTES",
    "MAX_GOALS",
    "MAX_OBSTACLES",
    "MAX_SIZE",
    "MAX_TIME_LIMIT",
    "MAX_WALK_SPEED",
    "Meta",
    "Track",
    "Trunk",
    "Wall",
    "dump_env",
    "load_env",
    "parse_env",
    "save_env",
]

#: Body of every person (companion and bots): a vertical cylinder (SPEC §2).
_PEOPLE = PeopleParams()

# libyaml's C dumper when present (10x faster on fields of 200 columns); the reader is
# nasfm.loaders.load_yaml (libyaml's C parser too)
_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)

ENV_TYPES = ("A", "B", "D", "K", "L", "M", "C", "Lab", "Paths", "Collision", "Real", "custom")


#: Maxima of an environment file (module docstring): larger values are refused on load.
MAX_FILE_BYTES = 1_000_000  # bytes; generated files are below 20 kB
MAX_TIME_LIMIT = 3600.0  # s (108,000 frames); the thesis's episodes last 180 s at most
MAX_GOALS = 1000
MAX_BOTS = 200
MAX_OBSTACLES = 5000  # walls + trunks + canopies
MAX_COORD = 10_000.0  # m, |x|, |y|, |z| of every point
MAX_SIZE = 1000.0  # m, radii, heights and box sizes
MAX_WALK_SPEED = 5.0  # m/s, desired speeds of the companion and the bots
MAX_DRONE_SPEED = 20.0  # m/s, each component of the drone's start velocity
MAX_TRACK_POINTS = 20_000  # samples of one recorded track (11 min at 30 Hz)


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number (not NaN or inf)")
    return v


def _coordinate(v: float) -> float:
    if abs(v) > MAX_COORD:
        raise ValueError(f"{v:g} m lies beyond the maximum coordinate ±{MAX_COORD:g} m")
    return v


_Number = Annotated[float, Field(strict=True), AfterValidator(_finite)]
Finite = Annotated[_Number, AfterValidator(_coordinate)]
Positive = Annotated[_Number, Field(gt=0, le=MAX_SIZE)]
NonNeg = Annotated[_Number, Field(ge=0, le=MAX_TIME_LIMIT)]
WalkSpeed = Annotated[_Number, Field(gt=0, le=MAX_WALK_SPEED)]
DroneSpeed = Annotated[_Number, Field(ge=-MAX_DRONE_SPEED, le=MAX_DRONE_SPEED)]
Angle = Annotated[_Number, Field(ge=-1000.0, le=1000.0)]
Flag = Annotated[bool, Field(strict=True)]
Count = Annotated[int, Field(strict=True)]
Vec2 = tuple[Finite, Finite]
Vec3 = tuple[Finite, Finite, Finite]


class Meta(Frozen):
    """Where an environment came from."""

    type: str = Field("custom", description="environment type: " + ", ".join(ENV_TYPES))
    seed: Count | None = Field(None, description="seed of the generator that made it")
    index: Count | None = Field(None, description="index within the generated set")
    name: str | None = None

    @model_validator(mode="after")
    def _known_type(self) -> Meta:
        if self.type not in ENV_TYPES:
            raise ValueError(f"type {self.type!r} is not one of {', '.join(ENV_TYPES)}")
        return self


class Drone(Frozen):
    """Drone start state."""

    position: Vec3 = Field(description="start position, m")
    velocity: tuple[DroneSpeed, DroneSpeed, DroneSpeed] = Field(
        (0.0, 0.0, 0.0), description="start velocity, m/s"
    )


def _sensing_name(name: str) -> str:
    if name not in SENSING_NAMES:
        raise ValueError(f"{name!r} is not one of {', '.join(SENSING_NAMES)}")
    return name


class FlightBlock(Frozen):
    """What the drone flies under by default in this environment (``flight:``).

    The same names as ``nasfm simulate --flight/--sensing/--wind/--latency`` (one table:
    :data:`nasfm.config.SENSING_NAMES`); the command line overrides the file field by field
    (:func:`nasfm.sim.conditions.resolve_conditions`).
    """

    model: FlightName = Field(FlightName.IDEAL, description="ideal, quadrotor or ardrone")
    sensing: Annotated[str, Field(strict=True), AfterValidator(_sensing_name)] = Field(
        "exact", description=", ".join(SENSING_NAMES)
    )
    wind: WindMode = Field(WindMode.NONE, description="none, steady or gusts")
    latency: int | None = Field(
        None, ge=0, le=64, description="command latency, control steps (default: 0 exact, else 1)"
    )

    @model_validator(mode="after")
    def _wind_needs_a_body(self) -> FlightBlock:
        if self.model is FlightName.IDEAL and self.wind is not WindMode.NONE:
            raise ValueError("wind: the ideal point mass obeys its command; set model too")
        return self


class Track(Frozen):
    """A recorded walk: the person is at ``positions[k]`` at ``times[k]`` seconds.

    A tracked person moves exactly along its recording (linear between samples, standing
    at the last position after the end) and never reacts to anyone: real people recorded
    without a drone. The first sample is the person's start. A walk no person could make
    (too fast, too abrupt: :mod:`nasfm.world.walks`) is refused, and so are goals off it.
    """

    times: list[NonNeg] = Field(description="sample times, s, from 0, increasing",
                                min_length=2, max_length=MAX_TRACK_POINTS)  # fmt: skip
    positions: list[Vec2] = Field(description="ground positions at those times, m",
                                  min_length=2, max_length=MAX_TRACK_POINTS)  # fmt: skip

    @model_validator(mode="after")
    def _check(self) -> Track:
        if len(self.times) != len(self.positions):
            raise ValueError(
                f"positions: {len(self.positions)} positions for {len(self.times)} times"
            )
        if self.times[0] != 0.0:
            raise ValueError(f"times[0]: {self.times[0]} s, a track starts at 0 s")
        for k in range(1, len(self.times)):
            if not self.times[k] > self.times[k - 1]:
                raise ValueError(
                    f"times[{k}]: {self.times[k]} s is not after times[{k - 1}] = "
                    f"{self.times[k - 1]} s"
                )
        return self


def _check_track(start: tuple[float, float], goals: dict[str, Any], track: Track | None) -> None:
    """Refuse a track away from its person's start, one no person could walk, or goals off it.

    Args:
        start: the person's start, m.
        goals: ``{field: (x, y)}``, the person's goals in order.
        track: the recorded walk, if any.
    """
    if track is None:
        return
    if math.dist(start, track.positions[0]) > 1e-6:
        first = tuple(track.positions[0])
        raise ValueError(f"track.positions[0]: {first} is not the start {tuple(start)}")
    positions = np.asarray(track.positions)
    bad = impossible_step(np.asarray(track.times), positions)
    if bad is not None:
        raise ValueError(f"track.positions[{bad[0]}]: {bad[1]}")
    bad = goals_off_walk(list(goals.values()), positions)
    if bad is not None:
        raise ValueError(f"{list(goals)[bad[0]]}: {bad[1]}")


class Companion(Frozen):
    """The accompanied person: walks through ``goals`` in order (or along ``track``)."""

    position: Vec2 = Field(description="start position on the ground, m")
    goals: list[Vec2] = Field(
        description="goals on the ground, visited in order, m", max_length=MAX_GOALS
    )
    wait: list[NonNeg] | None = Field(
        None, description="seconds to stand still at each goal (one per goal)", max_length=MAX_GOALS
    )
    speed: WalkSpeed = Field(0.7, description="desired walking speed, m/s")
    goals_hidden: Flag = Field(False, description="goals are not shown to the expert (Lab)")
    track: Track | None = Field(
        None, description="a recorded walk followed exactly (the goals then say where it ends)"
    )

    @model_validator(mode="after")
    def _check(self) -> Companion:
        if len(self.goals) == 0:
            raise ValueError("goals: must hold at least one goal")
        _check_track(self.position, {f"goals[{i}]": g for i, g in enumerate(self.goals)},
                     self.track)  # fmt: skip
        if self.wait is not None and len(self.wait) != len(self.goals):
            raise ValueError(
                f"wait: has {len(self.wait)} values but there are {len(self.goals)} goals"
            )
        return self


class Bot(Frozen):
    """A pedestrian walking from ``start`` to ``goal`` and back, forever (or along ``track``)."""

    start: Vec2
    goal: Vec2
    speed: WalkSpeed = Field(0.8, description="desired walking speed, m/s")
    track: Track | None = Field(None, description="a recorded walk followed exactly")

    @model_validator(mode="after")
    def _check(self) -> Bot:
        _check_track(self.start, {"goal": self.goal}, self.track)
        return self


class Wall(Frozen):
    """A box of any size and yaw (walls, beams of bridges)."""

    center: Vec3 = Field(description="centre of the box, m")
    size: tuple[Positive, Positive, Positive] = Field(description="full extent along its axes, m")
    yaw: Angle = Field(0.0, description="rotation about z, rad")


class Trunk(Frozen):
    """A vertical cylinder standing on the floor (columns, tree trunks)."""

    center: Vec2
    radius: Positive
    height: Positive


class Canopy(Frozen):
    """A sphere (tree crowns)."""

    center: Vec3
    radius: Positive


class Bounds(Frozen):
    """An axis-aligned box the drone must stay inside."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        for axis, lo, hi in zip("xyz", self.min, self.max, strict=True):
            if not lo < hi:
                raise ValueError(f"min.{axis} ({lo}) must be below max.{axis} ({hi})")
        return self


class EnvSpec(Frozen):
    """One environment: the people, the obstacles and the drone's start."""

    meta: Meta = Meta()
    drone: Drone
    companion: Companion
    bots: list[Bot] = Field([], max_length=MAX_BOTS)
    walls: list[Wall] = Field([], max_length=MAX_OBSTACLES)
    trunks: list[Trunk] = Field([], max_length=MAX_OBSTACLES)
    canopies: list[Canopy] = Field([], max_length=MAX_OBSTACLES)
    bounds: Bounds | None = None
    time_limit: _Number = Field(180.0, gt=0, le=MAX_TIME_LIMIT, description="episode time limit, s")
    end_on_contact: Flag = Field(False, description="end the episode at the drone's first contact")
    flight: FlightBlock | None = Field(None, description="the conditions flown under by default")

    @model_validator(mode="after")
    def _placement(self) -> EnvSpec:
        n_obstacles = len(self.walls) + len(self.trunks) + len(self.canopies)
        if n_obstacles > MAX_OBSTACLES:
            raise ValueError(
                f"walls: {n_obstacles} obstacles (walls + trunks + canopies) is more than "
                f"the maximum {MAX_OBSTACLES}"
            )
        self._check_bounds()
        self._check_drone_clear()

        comp = self.companion
        people = [("companion.position", comp.position)]
        people += [(f"goals[{i}]", g) for i, g in enumerate(comp.goals)]
        people += [(f"bots[{i}].start", b.start) for i, b in enumerate(self.bots)]
        people += [(f"bots[{i}].goal", b.goal) for i, b in enumerate(self.bots)]
        for where, (x, y) in people:
            for z in (0.05, _PEOPLE.height / 2, _PEOPLE.height - 0.05):
                clear, what = point_clearance(self, (x, y, z))
                if clear < 0.0:
                    raise ValueError(f"{where}: ({x}, {y}) lies inside {what}")
        clear, what = point_clearance(self, self.drone.position)
        if clear < 0.0:
            raise ValueError(f"drone.position: {self.drone.position} lies inside {what}")
        if self.drone.position[2] < 0.0:
            raise ValueError(f"drone.position: z = {self.drone.position[2]} is below the floor")
        if self.bounds is not None:
            lo, hi = self.bounds.min, self.bounds.max
            for axis, v, a, b in zip("xyz", self.drone.position, lo, hi, strict=True):
                if not a <= v <= b:
                    raise ValueError(f"drone.position.{axis}: {v} lies outside bounds [{a}, {b}]")
            for where, (x, y) in people:
                if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
                    raise ValueError(f"{where}: ({x}, {y}) lies outside bounds")
        return self

    def _check_drone_clear(self) -> None:
        """Refuse a drone that starts inside a person's body (the companion or a bot)."""
        x, y, z = self.drone.position
        people = [("companion", self.companion.position)]
        people += [(f"bots[{i}]", b.start) for i, b in enumerate(self.bots)]
        for who, (px, py) in people:
            if z <= _PEOPLE.height and math.hypot(x - px, y - py) < _PEOPLE.radius:
                raise ValueError(
                    f"drone.position: ({x}, {y}, {z}) lies inside the body of {who} "
                    f"(a cylinder of radius {_PEOPLE.radius} m and height {_PEOPLE.height} m "
                    f"at ({px}, {py}))"
                )

    def _check_bounds(self) -> None:
        """Refuse an obstacle that lies entirely outside the bounds (its box misses them)."""
        if self.bounds is None:
            return
        lo, hi = self.bounds.min, self.bounds.max
        boxes = []
        for i, w in enumerate(self.walls):
            r = max(w.size) / 2 * math.sqrt(3)  # a box of any yaw lies within this of its centre
            boxes.append((f"walls[{i}]", [c - r for c in w.center], [c + r for c in w.center]))
        for i, t in enumerate(self.trunks):
            (cx, cy), r = t.center, t.radius
            boxes.append((f"trunks[{i}]", [cx - r, cy - r, 0.0], [cx + r, cy + r, t.height]))
        for i, c in enumerate(self.canopies):
            r = c.radius
            boxes.append((f"canopies[{i}]", [v - r for v in c.center], [v + r for v in c.center]))
        for where, bmin, bmax in boxes:
            if any(bmax[k] < lo[k] or bmin[k] > hi[k] for k in range(3)):
                raise ValueError(f"{where}: lies entirely outside bounds {list(lo)}–{list(hi)}")

    @property
    def env_type(self) -> str:
        return self.meta.type


class EnvFileError(InputError):
    """A malformed environment file: the message names the file, the field and the reason."""


def parse_env(data: Any, source: str = "<memory>") -> EnvSpec:
    """Validate a mapping (parsed YAML) as an :class:`EnvSpec`.

    Raises:
        EnvFileError: ``"<source>: <field>: <reason>"``.
    """
    return validate(EnvSpec, data, source, EnvFileError)


def load_env(path: str | os.PathLike[str]) -> EnvSpec:
    """Read and validate one environment file (YAML, UTF-8, at most :data:`MAX_FILE_BYTES`).

    Raises:
        EnvFileError: ``"<path>: <field or line N>: <reason>"``.
    """
    path = Path(path)
    text = read_text(path, MAX_FILE_BYTES, EnvFileError)
    data = load_yaml(text, str(path), EnvFileError)
    return parse_env(data, str(path))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    return value


def dump_env(env: EnvSpec) -> str:
    """The YAML text of an environment (defaults left out; round-trips exactly)."""
    data = _plain(env.model_dump(mode="python", exclude_defaults=True))
    data.setdefault("meta", {})
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=100)


def save_env(env: EnvSpec, path: str | os.PathLike[str]) -> None:
    """Write an environment file atomically."""
    atomic_write_text(path, dump_env(env))
