"""The batched world: what never changes in an episode (statics) and what each step changes (state).

A :class:`WorldBatch` holds ``B`` environments as two parts:

- :class:`Statics`: the obstacles (:class:`~nasfm.world.geometry.Solids`), the bounds, the
  companion's goals and their waits, the bots' homes and aways, desired speeds, masks, the
  noise key, the time limit, ``end_on_contact`` and the time step ``dt``. Built once by
  :func:`from_specs`; :func:`~nasfm.sim.engine.step` passes it on without copying.
- :class:`State`: the people, the drone (a :class:`~nasfm.sim.flight.FlightState` of the
  flight model), time, the goal cursor, waits, counters, done / outcome / contact.

Ragged contents (people, goals, solids) are padded to the largest environment of the batch
and masked; padded entries are zero and never change a result. Person 0 of every
environment is the companion; persons 1.. are bots. Controllers receive the composite
:class:`WorldBatch` and read its fields as properties (``world.drone_pos``,
``world.goals``, ``world.solids`` ...).

Shapes use ``B`` (environments), ``P`` (people), ``G`` (goals). Units: m, m/s, m/s², s;
world frame, z up.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import math
from collections.abc import Sequence

import numpy as np

from ..config import SimParams
from ..world.geometry import Solids, solids_of
from ..world.spec import EnvSpec, dump_env
from .flight import FlightModel, FlightState
from .flight.ideal import IdealFlight

__all__ = [
    "CONTACT_KINDS",
    "Contact",
    "Outcome",
    "State",
    "Statics",
    "WorldBatch",
    "concat",
    "env_noise_key",
    "from_specs",
    "take",
]

_DEFAULT = SimParams()


class Outcome(enum.IntEnum):
    """How an episode ended (``RUNNING`` while it has not)."""

    RUNNING = 0
    REACHED = 1  # the companion reached its last goal
    TIMEOUT = 2  # the time limit passed
    COLLISION = 3  # the drone touched something and the environment ends on contact


class Contact(enum.IntFlag):
    """What the drone touches in a frame (a bit mask; 0 = nothing)."""

    NONE = 0
    OBSTACLE = 1  # wall, trunk or canopy
    FLOOR = 2
    PERSON = 4  # companion or bot
    BOUNDS = 8


#: What the drone can touch, each kind's bit and name, in the order the tables give them.
CONTACT_KINDS: tuple[tuple[Contact, str], ...] = (
    (Contact.PERSON, "person"),
    (Contact.OBSTACLE, "obstacle"),
    (Contact.FLOOR, "floor"),
    (Contact.BOUNDS, "bounds"),
)


def _take_fields(obj, index):
    """A dataclass of batched fields with environments ``index`` selected."""

    def pick(v):
        if isinstance(v, np.ndarray):
            return v[index]
        return v.take(index) if hasattr(v, "take") else v  # Solids, FlightState; dt as is

    return type(obj)(**{f.name: pick(getattr(obj, f.name)) for f in dataclasses.fields(obj)})


@dataclasses.dataclass(frozen=True)
class Statics:
    """What never changes in an episode, for ``B`` environments. Read-only."""

    solids: Solids  # walls, trunks, canopies and bounds
    people_mask: np.ndarray  # (B, P) bool
    people_speed: np.ndarray  # (B, P) m/s, desired speed
    bot_home: np.ndarray  # (B, P, 2) m, a bot's start (it loops home <-> away)
    bot_away: np.ndarray  # (B, P, 2) m, a bot's goal
    goals: np.ndarray  # (B, G, 2) m, the companion's goals
    goals_mask: np.ndarray  # (B, G) bool
    goals_wait: np.ndarray  # (B, G) s, standing time at each goal
    noise_key: np.ndarray  # (B,) uint64, key of the people's noise
    max_steps: np.ndarray  # (B,) int64, time limit in frames of dt
    end_on_contact: np.ndarray  # (B,) bool
    dt: float  # s, the time step these statics were built for (``SimParams.dt``)
    tracked: np.ndarray  # (B, P) bool, the person follows a recorded track
    track: np.ndarray  # (B, P, T, 2) m, a tracked person's position at frame k (k < T)
    track_end: np.ndarray  # (B,) int64, the frame a tracked companion's recording ends
    # (its last sample's, to 0.1 ms: files round times)

    def take(self, index) -> Statics:
        """Select environments (index array or slice)."""
        return _take_fields(self, index)


@dataclasses.dataclass(frozen=True)
class State:
    """What each step changes, for ``B`` environments. Read-only: ``step`` makes a new one."""

    step: np.ndarray  # (B,) int64, frames elapsed
    drone: FlightState  # the flight model's state: pos (B, 3) m, vel (B, 3) m/s, acc (B, 3) m/s²
    people_pos: np.ndarray  # (B, P, 2) m, on the ground (0 = companion)
    people_vel: np.ndarray  # (B, P, 2) m/s
    people_target: np.ndarray  # (B, P, 2) m, where each person walks now
    goal_index: np.ndarray  # (B,) int64, the companion's current goal
    wait_left: np.ndarray  # (B,) s, standing time left at the current goal (0 = walking)
    done: np.ndarray  # (B,) bool
    outcome: np.ndarray  # (B,) int8, an :class:`Outcome`
    contact: np.ndarray  # (B,) int8, :class:`Contact` bits of the last step
    n_contacts: np.ndarray  # (B,) int64, contact onsets so far (frames where a contact begins)
    contact_frames: np.ndarray  # (B,) int64, frames spent in contact so far

    def take(self, index) -> State:
        """Select environments (index array or slice)."""
        return _take_fields(self, index)

    def replace(self, **changes) -> State:
        return dataclasses.replace(self, **changes)


_STATE_FIELDS = frozenset(f.name for f in dataclasses.fields(State))
_DRONE_FIELDS = {"drone_pos": "pos", "drone_vel": "vel", "drone_acc": "acc"}


def _of_state(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.state, name), doc=doc)


def _of_drone(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.state.drone, name), doc=doc)


def _of_statics(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.statics, name), doc=doc)


@dataclasses.dataclass(frozen=True)
class WorldBatch:
    """``B`` environments: their :class:`Statics` and their :class:`State`, read as one.

    The fields of both parts are properties of the batch (``world.goals``, ``world.done``);
    the drone's are ``drone_pos``, ``drone_vel`` and ``drone_acc``.
    """

    statics: Statics
    state: State

    # the state
    step = _of_state("step", "(B,) int64, frames elapsed")
    people_pos = _of_state("people_pos", "(B, P, 2) m, on the ground (0 = companion)")
    people_vel = _of_state("people_vel", "(B, P, 2) m/s")
    people_target = _of_state("people_target", "(B, P, 2) m, where each person walks now")
    goal_index = _of_state("goal_index", "(B,) int64, the companion's current goal")
    wait_left = _of_state("wait_left", "(B,) s, standing time left at the current goal")
    done = _of_state("done", "(B,) bool")
    outcome = _of_state("outcome", "(B,) int8, an Outcome")
    contact = _of_state("contact", "(B,) int8, Contact bits of the last step")
    n_contacts = _of_state("n_contacts", "(B,) int64, contact onsets so far")
    contact_frames = _of_state("contact_frames", "(B,) int64, frames in contact so far")
    drone_pos = _of_drone("pos", "(B, 3) m")
    drone_vel = _of_drone("vel", "(B, 3) m/s")
    drone_acc = _of_drone("acc", "(B, 3) m/s², the acceleration realised in the last step")
    # the statics
    solids = _of_statics("solids", "the obstacles and bounds (a Solids)")
    people_mask = _of_statics("people_mask", "(B, P) bool")
    people_speed = _of_statics("people_speed", "(B, P) m/s, desired speed")
    bot_home = _of_statics("bot_home", "(B, P, 2) m")
    bot_away = _of_statics("bot_away", "(B, P, 2) m")
    goals = _of_statics("goals", "(B, G, 2) m")
    goals_mask = _of_statics("goals_mask", "(B, G) bool")
    goals_wait = _of_statics("goals_wait", "(B, G) s")
    noise_key = _of_statics("noise_key", "(B,) uint64")
    max_steps = _of_statics("max_steps", "(B,) int64, time limit in frames")
    end_on_contact = _of_statics("end_on_contact", "(B,) bool")
    dt = _of_statics("dt", "s, the time step")

    @property
    def batch_size(self) -> int:
        return self.state.step.shape[0]

    @property
    def time(self) -> np.ndarray:
        """(B,) s, simulated time."""
        return self.state.step * self.statics.dt

    @property
    def companion_pos(self) -> np.ndarray:
        """(B, 2) m."""
        return self.state.people_pos[:, 0]

    @property
    def companion_vel(self) -> np.ndarray:
        """(B, 2) m/s."""
        return self.state.people_vel[:, 0]

    def replace(self, **changes) -> WorldBatch:
        """A batch with some state fields (or ``drone_pos/vel/acc``, ``statics``) replaced."""
        statics = changes.pop("statics", self.statics)
        drone = {_DRONE_FIELDS[k]: changes.pop(k) for k in list(changes) if k in _DRONE_FIELDS}
        unknown = set(changes) - _STATE_FIELDS
        if unknown:
            raise TypeError(f"WorldBatch.replace: not state fields: {sorted(unknown)}")
        if drone:
            changes["drone"] = changes.get("drone", self.state.drone).replace(**drone)
        state = dataclasses.replace(self.state, **changes) if changes else self.state
        return WorldBatch(statics, state)


def env_noise_key(env: EnvSpec) -> int:
    """A 64-bit key for the people's noise, fixed by the environment's content."""
    digest = hashlib.blake2b(dump_env(env).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little")


def _pad(
    rows: list[list], width: int, fill_shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    n = len(rows)
    out = np.zeros((n, width, *fill_shape))
    mask = np.zeros((n, width), dtype=bool)
    for b, r in enumerate(rows):
        if r:
            out[b, : len(r)] = np.asarray(r, dtype=np.float64).reshape(len(r), *fill_shape)
            mask[b, : len(r)] = True
    return out, mask


def max_steps_of(time_limit: float, dt: float) -> int:
    """Frames of ``dt`` in a time limit of ``time_limit`` s (rounded up)."""
    return math.ceil(time_limit / dt - 1e-9)


def _tracks(
    specs: Sequence[EnvSpec], P: int, max_steps: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``tracked`` (B, P) and ``track`` (B, P, T, 2): recorded tracks on the frame clock.

    Frame k of a tracked person is its recording at k·dt, linear between samples and the
    last sample after the end. ``T`` covers the longest episode with a track (1 if none).
    """
    B = len(specs)
    tracked = np.zeros((B, P), dtype=np.bool_)
    people = [[s.companion.track] + [b.track for b in s.bots] for s in specs]
    with_track = [b for b in range(B) if any(t is not None for t in people[b])]
    T = int(max((max_steps[b] + 1 for b in with_track), default=1))
    track = np.zeros((B, P, T, 2))
    for b in with_track:
        t = np.arange(int(max_steps[b]) + 1) * dt
        for p, tr in enumerate(people[b]):
            if tr is None:
                continue
            times, xy = np.asarray(tr.times), np.asarray(tr.positions, dtype=np.float64)
            track[b, p, : len(t), 0] = np.interp(t, times, xy[:, 0])
            track[b, p, : len(t), 1] = np.interp(t, times, xy[:, 1])
            track[b, p, len(t) :] = track[b, p, len(t) - 1]
            tracked[b, p] = True
    return tracked, track


def from_specs(
    specs: Sequence[EnvSpec],
    noise_keys: Sequence[int] | None = None,
    params: SimParams = _DEFAULT,
    flight: FlightModel | None = None,
) -> WorldBatch:
    """Build the initial batch of a list of environments of any mix of types.

    Args:
        specs: the environments.
        noise_keys: one 64-bit key per environment for the people's noise;
            default :func:`env_noise_key` (so an environment always plays the same way).
        params: the simulator's settings; ``params.dt`` sets the time base (``max_steps``,
            ``time``). Step the batch with the same ``params``.
        flight: the drone's flight model (default the ideal point mass of ``params``);
            step the batch with the same model.
    """
    if len(specs) == 0:
        raise ValueError("from_specs: at least one environment is needed")
    B = len(specs)
    if noise_keys is None:
        noise_keys = [env_noise_key(s) for s in specs]
    flight = flight or IdealFlight.of(params)
    P = max(1 + len(s.bots) for s in specs)
    G = max(len(s.companion.goals) for s in specs)

    pos = [[s.companion.position] + [b.start for b in s.bots] for s in specs]
    people_pos, people_mask = _pad(pos, P, (2,))
    speed, _ = _pad([[s.companion.speed] + [b.speed for b in s.bots] for s in specs], P, ())
    away, _ = _pad([[s.companion.goals[0]] + [b.goal for b in s.bots] for s in specs], P, (2,))
    goals, goals_mask = _pad([list(s.companion.goals) for s in specs], G, (2,))
    wait, _ = _pad([list(s.companion.wait or [0.0] * len(s.companion.goals)) for s in specs], G, ())
    dt = params.dt
    max_steps = np.array([max_steps_of(s.time_limit, dt) for s in specs], dtype=np.int64)
    tracked, track = _tracks(specs, P, max_steps, dt)
    track_end = np.array([0 if s.companion.track is None
                          else math.ceil(s.companion.track.times[-1] / dt - 1e-4)
                          for s in specs], dtype=np.int64)  # fmt: skip
    statics = Statics(
        solids=solids_of(specs),
        people_mask=people_mask,
        people_speed=speed,
        bot_home=people_pos.copy(),
        bot_away=away,
        goals=goals,
        goals_mask=goals_mask,
        goals_wait=wait,
        noise_key=np.array(noise_keys, dtype=np.uint64),
        max_steps=max_steps,
        end_on_contact=np.array([s.end_on_contact for s in specs]),
        dt=dt,
        tracked=tracked,
        track=track,
        track_end=track_end,
    )
    drone = flight.initial(
        np.array([s.drone.position for s in specs], dtype=np.float64),
        np.array([s.drone.velocity for s in specs], dtype=np.float64),
    )
    state = State(
        step=np.zeros(B, dtype=np.int64),
        drone=drone,
        people_pos=people_pos,
        people_vel=np.zeros_like(people_pos),
        people_target=away.copy(),
        goal_index=np.zeros(B, dtype=np.int64),
        wait_left=np.zeros(B),
        done=np.zeros(B, dtype=bool),
        outcome=np.zeros(B, dtype=np.int8),
        contact=np.zeros(B, dtype=np.int8),
        n_contacts=np.zeros(B, dtype=np.int64),
        contact_frames=np.zeros(B, dtype=np.int64),
    )
    return WorldBatch(statics, state)


def take(world: WorldBatch, index) -> WorldBatch:
    """Select environments of a batch (``index``: int, slice, or index array); keeps padding."""
    if isinstance(index, int | np.integer):
        index = [int(index)]
    return WorldBatch(world.statics.take(index), world.state.take(index))


def concat(worlds: Sequence[WorldBatch]) -> WorldBatch:
    """Stack batches of the same padding (same ``P``, ``G`` and solids width) into one."""

    def cat(parts):
        first = parts[0]
        if isinstance(first, np.ndarray):
            return np.concatenate(parts)
        if dataclasses.is_dataclass(first):
            return type(first)(
                **{
                    f.name: cat([getattr(p, f.name) for p in parts])
                    for f in dataclasses.fields(first)
                }
            )
        return first  # dt

    return WorldBatch(cat([w.statics for w in worlds]), cat([w.state for w in worlds]))
