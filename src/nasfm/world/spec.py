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

import math
import os
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import AfterValidator, Field, ValidationError, model_validator

from ..config import Frozen, PeopleParams
from ..io_utils import atomic_write_text
from .geometry import point_clearance

__all__ = [
    "Bounds",
    "Bot",
    "Canopy",
    "Companion",
    "Drone",
    "EnvFileError",
    "EnvSpec",
    "Meta",
    "Trunk",
    "Wall",
    "dump_env",
    "load_env",
    "parse_env",
    "save_env",
]

#: Body of every person (companion and bots): a vertical cylinder (SPEC §2).
_PEOPLE = PeopleParams()

# libyaml's C loader and dumper when present (10x faster on fields of 200 columns)
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)

ENV_TYPES = ("A", "B", "D", "K", "L", "M", "C", "Lab", "Paths", "Collision", "custom")


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number (not NaN or inf)")
    return v


Finite = Annotated[float, AfterValidator(_finite)]
Positive = Annotated[float, AfterValidator(_finite), Field(gt=0)]
NonNeg = Annotated[float, AfterValidator(_finite), Field(ge=0)]
Vec2 = tuple[Finite, Finite]
Vec3 = tuple[Finite, Finite, Finite]


class Meta(Frozen):
    """Where an environment came from."""

    type: str = Field("custom", description="environment type: " + ", ".join(ENV_TYPES))
    seed: int | None = Field(None, description="seed of the generator that made it")
    index: int | None = Field(None, description="index within the generated set")
    name: str | None = None

    @model_validator(mode="after")
    def _known_type(self) -> Meta:
        if self.type not in ENV_TYPES:
            raise ValueError(f"type {self.type!r} is not one of {', '.join(ENV_TYPES)}")
        return self


class Drone(Frozen):
    """Drone start state."""

    position: Vec3 = Field(description="start position, m")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="start velocity, m/s")


class Companion(Frozen):
    """The accompanied person: walks through ``goals`` in order."""

    position: Vec2 = Field(description="start position on the ground, m")
    goals: list[Vec2] = Field(description="goals on the ground, visited in order, m")
    wait: list[NonNeg] | None = Field(
        None, description="seconds to stand still at each goal (one per goal)"
    )
    speed: Positive = Field(0.7, description="desired walking speed, m/s")
    goals_hidden: bool = Field(False, description="goals are not shown to the expert (Lab)")

    @model_validator(mode="after")
    def _check(self) -> Companion:
        if len(self.goals) == 0:
            raise ValueError("goals: must hold at least one goal")
        if self.wait is not None and len(self.wait) != len(self.goals):
            raise ValueError(
                f"wait: has {len(self.wait)} values but there are {len(self.goals)} goals"
            )
        return self


class Bot(Frozen):
    """A pedestrian walking from ``start`` to ``goal`` and back, forever."""

    start: Vec2
    goal: Vec2
    speed: Positive = Field(0.8, description="desired walking speed, m/s")


class Wall(Frozen):
    """A box of any size and yaw (walls, beams of bridges)."""

    center: Vec3 = Field(description="centre of the box, m")
    size: tuple[Positive, Positive, Positive] = Field(description="full extent along its axes, m")
    yaw: Finite = Field(0.0, description="rotation about z, rad")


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
    bots: list[Bot] = []
    walls: list[Wall] = []
    trunks: list[Trunk] = []
    canopies: list[Canopy] = []
    bounds: Bounds | None = None
    time_limit: Positive = Field(180.0, description="episode time limit, s")
    end_on_contact: bool = Field(False, description="end the episode at the drone's first contact")

    @model_validator(mode="after")
    def _placement(self) -> EnvSpec:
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

    @property
    def env_type(self) -> str:
        return self.meta.type


class EnvFileError(ValueError):
    """A malformed environment file: the message names the file, the field and the reason."""


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "missing field"
    path = _field_path(loc)
    if not loc:
        return msg
    head, sep, _ = msg.partition(":")
    if sep and head.replace("_", "").replace(".", "").isalnum() and " " not in head:
        # a model-level check names its own field first: join it to the path
        return f"{path}.{msg}"
    return f"{path}: {msg}"


def parse_env(data: Any, source: str = "<memory>") -> EnvSpec:
    """Validate a mapping (parsed YAML) as an :class:`EnvSpec`.

    Raises:
        EnvFileError: ``"<source>: <field>: <reason>"``.
    """
    if not isinstance(data, dict):
        raise EnvFileError(f"{source}: (top level): expected a mapping, got {type(data).__name__}")
    try:
        return EnvSpec.model_validate(data)
    except ValidationError as exc:
        raise EnvFileError(f"{source}: {_first_error(exc)}") from None


def load_env(path: str | os.PathLike[str]) -> EnvSpec:
    """Read and validate one environment file (YAML)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise EnvFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "(parse)"
        raise EnvFileError(f"{path}: {where}: not valid YAML") from None
    return parse_env(data, str(path))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def dump_env(env: EnvSpec) -> str:
    """The YAML text of an environment (defaults left out; round-trips exactly)."""
    data = _plain(env.model_dump(mode="python", exclude_defaults=True))
    data.setdefault("meta", {})
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=100)


def save_env(env: EnvSpec, path: str | os.PathLike[str]) -> None:
    """Write an environment file atomically."""
    atomic_write_text(path, dump_env(env))
