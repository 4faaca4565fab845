"""The conditions a drone flies in: its flight model, what it senses, and the wind.

One :class:`Conditions` value names all three parts of SPEC §13's realistic flight:

* ``flight`` — the drone stage (:data:`~nasfm.sim.flight.FLIGHT_MODELS`): ``ideal`` (the
  point mass that obeys every command at once; the default, and every result of the
  thesis's tables), ``quadrotor`` (rigid body behind a cascaded autopilot) or ``ardrone``
  (the thesis's velocity-command interface and the AR.Drone 2.0's sluggish loop);
* ``sensing`` — what the controller sees of the drone and the people, and how late its
  command arrives (:class:`~nasfm.sim.sensing.SensingParams`);
* ``wind`` — still air, a steady wind or Dryden gusts (:class:`~nasfm.sim.wind.WindParams`).

:func:`~nasfm.sim.rollout.rollout` takes one (``conditions=``). :data:`PRESETS` holds named
conditions, all of them the robustness study's (:data:`STUDY_PRESETS`, the report's Table
8.5): four with the map, two with the world sensed on board (``+seen``). :func:`resolve_conditions`
is the one rule by which the command line's ``--flight/--sensing/--wind/--latency`` and an
environment file's ``flight:`` block combine (field by field, the command line first); it
says where each part came from (:class:`Flown`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from pydantic import Field, field_validator, model_validator

from ..config import SENSING_NAMES as _SENSING_TABLE
from ..config import Frozen
from ..world.spec import EnvSpec, FlightBlock
from .flight import FLIGHT_MODELS, FlightModel
from .onboard import Onboard
from .sensing import (
    ObstacleSource,
    PeopleFrame,
    PeopleSource,
    SensingMode,
    SensingParams,
    delay_command,
    observe,
    observe_people,
    sensing_initial,
)
from .state import WorldBatch
from .wind import WIND_MODES, WindMode, WindParams, wind_initial, wind_step

__all__ = [
    "IDEAL",
    "PARTS",
    "PRESETS",
    "SENSING_NAMES",
    "STEADY_WIND",
    "STUDY_PRESETS",
    "ConditionFlags",
    "Conditions",
    "Disturbances",
    "Flown",
    "block_conditions",
    "env_conditions",
    "parse_conditions",
    "resolve_conditions",
]


class Conditions(Frozen):
    """A flight model, a sensing model and a wind model, flown together."""

    flight: str = Field("ideal", description="flight model: ideal, quadrotor or ardrone")
    sensing: SensingParams = Field(SensingParams(), description="what the controller sees")
    wind: WindParams = Field(WindParams(), description="the air the drone flies in")
    vehicle: tuple[tuple[str, float], ...] = Field(
        (),
        description="overrides of the flight model's vehicle parameters, (field, value) pairs "
        "(e.g. a domain-randomised draw, nasfm.sim.randomise); empty: the documented vehicle",
    )

    @field_validator("flight")
    @classmethod
    def _known_flight(cls, name: str) -> str:
        if name not in FLIGHT_MODELS:
            names = ", ".join(FLIGHT_MODELS)
            raise ValueError(f"unknown flight model {name!r}: use one of {names}")
        return name

    @model_validator(mode="after")
    def _wind_needs_a_body(self) -> Conditions:
        if self.flight == "ideal" and self.wind.mode is not WindMode.NONE:
            raise ValueError(
                "the ideal point mass obeys its command whatever the air does: "
                "wind needs a flight model with drag (flight quadrotor or ardrone)"
            )
        return self

    @model_validator(mode="after")
    def _vehicle_needs_a_body(self) -> Conditions:
        if self.vehicle:
            if self.flight == "ideal":
                raise ValueError("vehicle parameters need a flight model with a vehicle "
                                 "(flight quadrotor or ardrone)")  # fmt: skip
            self.vehicle_params()  # an unknown field or a bad value is refused here
        return self

    def vehicle_params(self) -> Frozen | None:
        """The vehicle flown: the flight model's default with :attr:`vehicle` applied (None
        for ``ideal``)."""
        base = FLIGHT_MODELS[self.flight].default_vehicle
        if base is None:
            return None
        if not self.vehicle:
            return base
        return type(base).model_validate({**base.model_dump(), **dict(self.vehicle)})

    @property
    def is_ideal(self) -> bool:
        """True when nothing differs from the thesis's simulator (exact state, no delay)."""
        return self == IDEAL

    @property
    def label(self) -> str:
        """A short name: ``ideal``, ``quadrotor + mocap``, ``ardrone + onboard + gusts``..."""
        parts = [self.flight]
        if self.sensing.mode is not SensingMode.EXACT:
            parts.append(self.sensing.mode.value)
        if self.wind.mode is not WindMode.NONE:
            parts.append(self.wind.mode.value)
        if self.sensing.command_latency:
            parts.append(f"{self.sensing.command_latency}-step latency")
        if self.sensing.obstacles is ObstacleSource.RANGE:
            parts.append("range sensor")
        if self.sensing.people is PeopleSource.CAMERA:
            parts.append("people tracked")
        elif self.sensing.people_frame is PeopleFrame.DRONE:
            parts.append("camera")
        if self.sensing.people_sigma:
            parts.append(f"people ± {self.sensing.people_sigma:g} m")
        if self.vehicle:
            parts.append("vehicle " + ", ".join(f"{k} {v:.3g}" for k, v in self.vehicle))
        return " + ".join(parts)

    def flight_model(self) -> FlightModel | None:
        """The flight model to fly (None for ``ideal``: the simulator's fused point mass)."""
        if self.flight == "ideal":
            return None
        model = FLIGHT_MODELS[self.flight]
        return model(params=self.vehicle_params()) if self.vehicle else model()


#: ``--sensing`` and ``flight.sensing`` names (one table, :data:`nasfm.config.SENSING_NAMES`):
#: how the drone's own state is measured, where the people are seen from (``onboard+camera``:
#: on-board odometry, the people seen by the drone's own camera), and whether the obstacles and
#: the people are sensed on board (``+seen``: the range sensor's local memory instead of the
#: map, the camera's tracks instead of the true people; :mod:`nasfm.sim.onboard`).
SENSING_NAMES: dict[str, tuple[SensingMode, PeopleFrame, bool]] = {
    name: (mode, PeopleFrame.DRONE if camera else PeopleFrame.WORLD, seen)
    for name, (mode, camera, seen) in _SENSING_TABLE.items()
}


def _sensing(mode: SensingMode, frame: PeopleFrame, seen: bool, latency: int) -> SensingParams:
    """The sensing a name of :data:`SENSING_NAMES` gives, with ``latency`` control steps."""
    return SensingParams(
        mode=mode, command_latency=latency, people_frame=frame,
        obstacles=ObstacleSource.RANGE if seen else ObstacleSource.MAP,
        people=PeopleSource.CAMERA if seen else PeopleSource.TRUTH,
    )  # fmt: skip


#: the thesis's simulator: the ideal point mass, exact state, still air
IDEAL = Conditions()

#: ``--wind steady``: a light breeze along +x, m/s (Beaufort 2)
STEADY_WIND = (2.0, 0.0, 0.0)

#: a radio link and an on-board loop take about one 30 Hz control step
_LINK = 1

#: The robustness study's conditions (the report's Table 8.5), by name.
PRESETS: dict[str, Conditions] = {
    "ideal": IDEAL,
    "quadrotor+mocap": Conditions(
        flight="quadrotor",
        sensing=SensingParams(mode=SensingMode.MOCAP, command_latency=_LINK),
    ),
    "quadrotor+mocap+gusts": Conditions(
        flight="quadrotor",
        sensing=SensingParams(mode=SensingMode.MOCAP, command_latency=_LINK),
        wind=WindParams(mode=WindMode.GUSTS),
    ),
    "ardrone+onboard": Conditions(
        flight="ardrone",
        sensing=SensingParams(mode=SensingMode.ONBOARD, command_latency=_LINK),
    ),
    # on-board sensing: obstacles from the range sensor's memory, people from the camera
    "quadrotor+mocap+gusts+seen": Conditions(
        flight="quadrotor",
        sensing=_sensing(SensingMode.MOCAP, PeopleFrame.DRONE, True, _LINK),
        wind=WindParams(mode=WindMode.GUSTS),
    ),
    "ardrone+onboard+seen": Conditions(
        flight="ardrone", sensing=_sensing(SensingMode.ONBOARD, PeopleFrame.DRONE, True, _LINK)
    ),
}

#: The conditions of the robustness study (the report's Table 8.5), in its order.
STUDY_PRESETS: dict[str, Conditions] = {
    name: PRESETS[name]
    for name in (
        "ideal",
        "quadrotor+mocap",
        "quadrotor+mocap+gusts",
        "ardrone+onboard",
        "quadrotor+mocap+gusts+seen",
        "ardrone+onboard+seen",
    )  # fmt: skip
}

#: The parts of the conditions a command line or a file names, and their file fields.
PARTS = {"flight": "model", "sensing": "sensing", "wind": "wind", "latency": "latency"}


class ConditionFlags(NamedTuple):
    """The command line's ``--flight/--sensing/--wind/--latency`` as given (None: not given).

    ``flight`` is a flight model or a preset of :data:`PRESETS` (which names every part).
    """

    flight: str | None = None
    sensing: str | None = None
    wind: str | None = None
    latency: int | None = None


class Flown(NamedTuple):
    """The conditions a command flies, and where each part came from.

    Attributes:
        conditions: what is flown.
        parts: ``(part, value, source)`` for flight, sensing, wind and latency; the source is
            ``flag --NAME``, ``preset NAME``, ``file PATH`` or ``default``.
    """

    conditions: Conditions
    parts: tuple[tuple[str, str, str], ...]

    @property
    def summary(self) -> str:
        """One line: ``flight quadrotor (flag --flight), sensing onboard (file k.yaml), ...``."""
        return ", ".join(f"{part} {value} ({source})" for part, value, source in self.parts)


def _sensing_name(sensing: SensingParams) -> str:
    """The name of a preset's sensing in :data:`SENSING_NAMES`."""
    seen = sensing.obstacles is ObstacleSource.RANGE and sensing.people is PeopleSource.CAMERA
    key = (sensing.mode, sensing.people_frame, seen)
    return next(name for name, named in SENSING_NAMES.items() if named == key)


def _check_names(flight: str, sensing: str, wind: str, where: dict[str, str]) -> None:
    """Refuse an unknown name, naming where it came from."""
    if flight not in FLIGHT_MODELS:
        names = [*FLIGHT_MODELS, *(p for p in PRESETS if p != "ideal")]
        raise ValueError(
            f"{where['flight']}unknown flight model {flight!r}: use one of {', '.join(names)}"
        )
    if sensing not in SENSING_NAMES:
        raise ValueError(
            f"{where['sensing']}unknown sensing {sensing!r}: use one of {', '.join(SENSING_NAMES)}"
        )
    if wind not in WIND_MODES:
        raise ValueError(
            f"{where['wind']}unknown wind {wind!r}: use one of {', '.join(WIND_MODES)}"
        )


def _merge(
    flags: ConditionFlags, block: FlightBlock | None, file: str | None
) -> tuple[dict[str, Any], dict[str, str], dict[str, str]]:
    """Per part: its name, its source, and the prefix a message about it starts with
    (``FILE: flight.FIELD: `` for a file's field), by :func:`resolve_conditions`'s rule."""
    names: dict[str, Any] = {"flight": "ideal", "sensing": "exact", "wind": "none", "latency": None}
    sources = dict.fromkeys(PARTS, "default")
    where = dict.fromkeys(PARTS, "")
    if block is not None:
        for part, field in PARTS.items():
            value = getattr(block, field)
            if field in block.model_fields_set and value is not None:
                names[part] = str(value) if part != "latency" else value
                sources[part] = f"file {file}" if file else "file"
                where[part] = f"{file}: flight.{field}: " if file else f"flight.{field}: "
    preset = flags.flight if flags.flight in PRESETS and flags.flight not in FLIGHT_MODELS else None
    if preset is not None:
        c = PRESETS[preset]
        given = {"flight": c.flight, "sensing": _sensing_name(c.sensing),
                 "wind": c.wind.mode.value, "latency": c.sensing.command_latency}  # fmt: skip
        for part, value in given.items():
            names[part], sources[part], where[part] = value, f"preset {preset}", ""
    for part, value in flags._asdict().items():
        if value is not None and not (part == "flight" and preset is not None):
            names[part], sources[part], where[part] = value, f"flag --{part}", ""
    return names, sources, where


def _refuse_wind_without_drag(wind: str, sources: dict[str, str], where: dict[str, str]) -> None:
    """The ideal point mass with wind: one line naming where the wind and the model came from."""
    if sources["wind"] == "flag --wind" and sources["flight"] == "default":
        raise ValueError(
            f"--wind {wind}: the ideal point mass obeys its command whatever the air does; "
            "use --flight quadrotor or ardrone"
        )
    named = f"--wind {wind}" if sources["wind"] == "flag --wind" else f"{where['wind']}{wind}"
    raise ValueError(
        f"{named}: the ideal point mass ({sources['flight']}) obeys its command whatever the "
        "air does; use --flight quadrotor or ardrone, or --wind none"
    )


def resolve_conditions(
    flags: ConditionFlags = ConditionFlags(),
    block: FlightBlock | None = None,
    file: str | None = None,
) -> Flown:
    """What a command flies: the one precedence rule of the command line and the files.

    Field by field, the first that names it wins: a flag (``--sensing``...), then a preset
    named by ``--flight`` (it names every part), then the field written in the environment
    file's ``flight:`` block, then the default (ideal, exact, none; a latency of 0 steps with
    exact sensing, else 1). An explicit ``--latency 0`` or ``--wind none`` overrides too.

    Args:
        flags: the command line's options as given.
        block: the environment file's ``flight:`` block (None: no file, or none in it).
        file: the environment file's path, for the sources and the messages.

    Raises:
        ValueError: an unknown name, or a combination that does not fly (wind without drag),
            naming where each part came from.
    """
    names, sources, where = _merge(flags, block, file)
    _check_names(names["flight"], names["sensing"], names["wind"], where)
    mode, frame, seen = SENSING_NAMES[names["sensing"]]
    if names["latency"] is None:
        names["latency"] = 0 if mode is SensingMode.EXACT else _LINK
    if names["flight"] == "ideal" and names["wind"] != "none":
        _refuse_wind_without_drag(names["wind"], sources, where)
    conditions = Conditions(
        flight=names["flight"],
        sensing=_sensing(mode, frame, seen, names["latency"]),
        wind=WindParams(
            mode=WIND_MODES[names["wind"]],
            mean=STEADY_WIND if names["wind"] == "steady" else (0, 0, 0),
        ),
    )
    steps = "step" if names["latency"] == 1 else "steps"
    shown = {**names, "latency": f"{names['latency']} {steps}"}
    return Flown(conditions, tuple((part, str(shown[part]), sources[part]) for part in PARTS))


def block_conditions(block: FlightBlock) -> Conditions:
    """The conditions an environment file's ``flight:`` block names (:class:`FlightBlock`)."""
    return resolve_conditions(ConditionFlags(), block).conditions


def env_conditions(
    env: EnvSpec, given: ConditionFlags | Conditions = ConditionFlags(), file: str | None = None
) -> Conditions:
    """What one environment is flown under (:func:`resolve_conditions`): the command line's
    ``given`` options over its file's ``flight:`` block, field by field. ``given`` may be
    :class:`Conditions` already resolved: they are flown as they are."""
    if isinstance(given, Conditions):
        return given
    return resolve_conditions(given, env.flight, file).conditions


def parse_conditions(
    flight: str | None = None,
    sensing: str | None = None,
    wind: str | None = None,
    latency: int | None = None,
) -> Conditions:
    """Conditions from the command line's names (no file: :func:`resolve_conditions`).

    Args:
        flight: a flight model (``ideal``, ``quadrotor``, ``ardrone``; default ideal) or a
            preset name of :data:`PRESETS` (the other names then override its parts).
        sensing: ``exact`` (the default), ``mocap``, ``onboard`` (the documented default noise
            levels), ``onboard+camera`` (on-board odometry, the people seen from the drone), or
            any of the first three with ``+seen`` (the obstacles and people sensed on board).
        wind: ``none`` (the default), ``steady`` (:data:`STEADY_WIND`) or ``gusts`` (Dryden
            turbulence of the documented intensity, no mean wind).
        latency: command latency, control steps (default: 0 with exact sensing, else one
            step, as in the presets).

    Raises:
        ValueError: an unknown name, or a combination that does not fly (wind without drag).
    """
    return resolve_conditions(ConditionFlags(flight, sensing, wind, latency)).conditions


class Disturbances:
    """The sensing and wind of one batched rollout under ``conditions`` (stateful).

    Per control step, in this order: :meth:`seen` (the world as the controller sees it),
    :meth:`command` (the command as the drone receives it), :meth:`air` (the wind over the
    step). Every draw is counter-based on the environment's key and step, so an
    environment's noise never depends on its batch.
    """

    def __init__(self, conditions: Conditions, world: WorldBatch) -> None:
        self.conditions = conditions
        self.dt = world.dt
        s = conditions.sensing
        self._sensor = sensing_initial(s, world.drone_pos, world.drone_vel, self.dt)
        self._gusts = wind_initial(conditions.wind, world.drone_pos, world.noise_key)
        #: the on-board perception (``+seen``), else None
        self.onboard = Onboard(s, world.batch_size) if s.on_board else None

    def seen(self, world: WorldBatch) -> WorldBatch:
        """``world`` with the drone and the people as measured now (the truth if exact), and
        the obstacles and people as sensed on board where the sensing says so."""
        measured = self._measured(world)
        return measured if self.onboard is None else self.onboard.sense(world, measured)

    def _measured(self, world: WorldBatch) -> WorldBatch:
        s = self.conditions.sensing
        if s.mode is SensingMode.EXACT and s.people_sigma == 0.0:
            return world
        pos, vel, self._sensor = observe(
            s, self._sensor, world.drone_pos, world.drone_vel, world.step, world.noise_key,
            self.dt,
        )  # fmt: skip
        changes = {"drone_pos": pos, "drone_vel": vel}
        people, people_vel = world.people_pos, world.people_vel
        if s.people_frame is PeopleFrame.DRONE:  # measured from the drone: its error moves them
            people = people + (pos[:, None, :2] - world.drone_pos[:, None, :2])
            people_vel = people_vel + (vel[:, None, :2] - world.drone_vel[:, None, :2])
            changes["people_vel"] = people_vel
        if s.people_sigma:
            people = observe_people(s, people, world.step, world.noise_key)
        if people is not world.people_pos:
            changes["people_pos"] = people
        return world.replace(**changes)

    def command(self, accel: np.ndarray) -> np.ndarray:
        """The command the drone receives now (``command_latency`` steps old; hover first)."""
        if self.conditions.sensing.command_latency == 0:
            return accel  # nothing to delay: no copy on every step
        delayed, self._sensor = delay_command(self.conditions.sensing, self._sensor, accel)
        return delayed

    def air(self, world: WorldBatch) -> np.ndarray | None:
        """The wind at each drone over the next step, m/s (None: still air)."""
        w = self.conditions.wind
        if w.mode is WindMode.NONE:
            return None
        wind, self._gusts = wind_step(
            w, self._gusts, world.drone_pos, world.drone_vel, world.step, world.noise_key, self.dt
        )
        return wind
