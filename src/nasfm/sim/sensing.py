"""What the controller sees: sensing models composable with any flight model.

Pure functions over a small frozen :class:`SensorState` (every buffer has the
batch axis first) configured by a frozen :class:`SensingParams`:

* :func:`observe` — the drone's own position and velocity as measured:

  - ``exact``: the truth;
  - ``mocap`` (an Optitrack-like motion-capture system): the position
    ``mocap_latency`` seconds old (linear interpolation between the
    buffered control-step samples, so a latency of k·dt is exactly k samples),
    plus white noise of ``mocap_sigma`` per axis; with probability
    ``mocap_dropout`` per step the sample is lost and the last one is held.
    The velocity is the finite difference of successive fresh samples (over
    the whole gap after a dropout), as a motion-capture pipeline computes it;
  - ``onboard`` (visual-inertial odometry): the position drifts as a random
    walk, ``drift_h`` m/√s per horizontal axis and ``drift_v`` vertically
    (the drift after T seconds has std ``drift·√T``). The velocity is either
    ``flow`` (default: an optical-flow-like measurement, the true velocity
    plus white noise of ``flow_sigma``) or ``differentiate`` (the finite
    difference of the drifting position: white noise of ``drift/√dt`` per
    axis, 0.8 m/s at 30 Hz with the default drift — mostly useless, kept to
    show why flow is used);

* :func:`observe_people` — people's positions with white noise of
  ``people_sigma`` per axis; seen by a tracker in the world frame
  (``people_frame = world``: the thesis's Optitrack on the companion, so a
  drifting estimate of the drone's own position puts the drone off beside
  them) or by the drone itself (``drone``: an on-board camera or a radio tag
  measures them relative to the drone, so the drone's own position error
  shifts them with it and the relative geometry stays true);
* :func:`delay_command` — the command reaches the drone ``command_latency``
  control steps late (a shift register of the last N commands; zero — hover
  — before the first N);
* ``obstacles`` and ``people`` — what the controller's world holds: the map and the true
  people (``map``, ``truth``), or what the drone senses on board (``range``: the obstacles
  its range sensor has seen, kept in a short local memory; ``camera``: the people its camera's
  detector sees, tracked, the companion by its own tag fix measured from the drone);
  :mod:`nasfm.sim.onboard` builds that world with the parameters held here.

All noise is counter-based (:mod:`nasfm.noise`): a value is a function of
``(key[b], step[b], channel)`` only, so an environment's observations never
depend on the batch it runs in. Each channel gets its own salt, and the
salted key differs from the raw key, so the sensing noise is independent of
the people's noise drawn from the same key by the simulator.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from numba import njit, prange
from pydantic import Field, model_validator

from .._arrays import batch_vector
from .._threads import threads_for
from ..config import Frozen, SensingMode
from ..noise import gauss2, mix64
from .local_map import LocalMapParams
from .people_detector import DetectorParams
from .range_sensor import RangeSensorParams
from .tracker import TrackerParams

__all__ = [
    "SENSING_MODES",
    "ObstacleSource",
    "PeopleFrame",
    "PeopleSource",
    "SensingMode",
    "SensingParams",
    "SensorState",
    "VelocitySource",
    "delay_command",
    "observe",
    "observe_people",
    "sensing_initial",
]


class PeopleFrame(enum.StrEnum):
    """Where the people are observed from."""

    WORLD = "world"
    DRONE = "drone"


class ObstacleSource(enum.StrEnum):
    """Where the controller's obstacles come from."""

    MAP = "map"  # the environment's solids, world frame (privileged)
    RANGE = "range"  # the range sensor's returns in the local memory, odometry frame


class PeopleSource(enum.StrEnum):
    """Where the controller's people come from."""

    TRUTH = "truth"  # every person, as observe_people measures them
    CAMERA = "camera"  # the companion's tag fix, then the camera's tracks (nasfm.sim.onboard)


class VelocitySource(enum.StrEnum):
    """Where the ``onboard`` velocity comes from."""

    FLOW = "flow"
    DIFFERENTIATE = "differentiate"


#: sensing modes by name
SENSING_MODES: dict[str, SensingMode] = {m.value: m for m in SensingMode}

# salts of the noise channels
_SALT_MOCAP = 0x6D6F636170000001
_SALT_DROPOUT = 0x6D6F636170000002
_SALT_DRIFT = 0x6472696674000003
_SALT_FLOW = 0x666C6F7700000004
_SALT_PEOPLE = 0x70656F706C650005


class SensingParams(Frozen):
    """The sensing model (see the module docstring)."""

    mode: SensingMode = Field(SensingMode.EXACT, description="exact, mocap or onboard")
    mocap_sigma: float = Field(
        0.001, ge=0, description="mocap position noise per axis, m (Optitrack: ~1 mm)"
    )
    mocap_latency: float = Field(
        0.010, ge=0, le=0.5, description="mocap latency, s (Optitrack: 5-20 ms)"
    )
    mocap_dropout: float = Field(
        0.01, ge=0, lt=1, description="probability per control step that a mocap sample is lost"
    )
    drift_h: float = Field(0.15, ge=0, description="on-board horizontal drift, m/√s per axis")
    drift_v: float = Field(0.02, ge=0, description="on-board vertical drift, m/√s")
    velocity: VelocitySource = Field(
        VelocitySource.FLOW, description="on-board velocity: flow or differentiate"
    )
    flow_sigma: float = Field(0.05, ge=0, description="optical-flow velocity noise per axis, m/s")
    people_sigma: float = Field(0.0, ge=0, description="noise on observed people positions, m")
    people_frame: PeopleFrame = Field(
        PeopleFrame.WORLD,
        description="people seen by a world-frame tracker (world) or from the drone (drone)",
    )
    command_latency: int = Field(0, ge=0, le=64, description="command delay, control steps")
    obstacles: ObstacleSource = Field(
        ObstacleSource.MAP, description="the controller's obstacles: map or range (sensed)"
    )
    people: PeopleSource = Field(
        PeopleSource.TRUTH, description="the controller's people: truth or camera (tracked)"
    )
    range_sensor: RangeSensorParams = Field(
        RangeSensorParams(), description="the range sensor (obstacles range)"
    )
    memory: LocalMapParams = Field(
        LocalMapParams(), description="the local memory of sensed cells (obstacles range)"
    )
    detector: DetectorParams = Field(DetectorParams(), description="the camera (people camera)")
    tracker: TrackerParams = Field(TrackerParams(), description="its tracker (people camera)")

    @model_validator(mode="after")
    def _camera_on_the_drone(self) -> SensingParams:
        if self.people is PeopleSource.CAMERA and self.people_frame is not PeopleFrame.DRONE:
            raise ValueError("people camera: the camera is on the drone, so people_frame must "
                             "be drone")  # fmt: skip
        return self

    @property
    def on_board(self) -> bool:
        """True when the controller's obstacles or people are sensed on board."""
        return self.obstacles is ObstacleSource.RANGE or self.people is PeopleSource.CAMERA


@dataclasses.dataclass(frozen=True)
class SensorState:
    """Buffers of the sensing model; batch axis first.

    Attributes:
        hist: (B, K, 3) m, the last K true positions, newest first (world frame).
        obs_pos: (B, 3) m, the last observed position.
        obs_vel: (B, 3) m/s, the last observed velocity.
        age: (B,) int, control steps since the last fresh mocap sample (0: this one).
        drift: (B, 3) m, the on-board position drift.
        cmd_buf: (B, N, 3) m/s², the last N commands, oldest first.
    """

    hist: np.ndarray
    obs_pos: np.ndarray
    obs_vel: np.ndarray
    age: np.ndarray
    drift: np.ndarray
    cmd_buf: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.obs_pos.shape[0]


@njit(cache=True, error_model="numpy", parallel=True)
def _normals(keys, steps, salt, out):
    """out[b, i] ~ N(0, 1): a function of (keys[b], steps[b], salt, i) only."""
    B, n = out.shape
    for b in prange(B):
        k = mix64(keys[b] ^ np.uint64(salt))
        for j in range((n + 1) // 2):
            g1, g2 = gauss2(k, steps[b], j)
            out[b, 2 * j] = g1
            if 2 * j + 1 < n:
                out[b, 2 * j + 1] = g2


@njit(cache=True, error_model="numpy", parallel=True)
def _uniforms(keys, steps, salt, out):
    """out[b] ~ U[0, 1): a function of (keys[b], steps[b], salt) only."""
    for b in prange(out.shape[0]):
        k = mix64(keys[b] ^ np.uint64(salt))
        h = mix64(k ^ mix64(np.uint64(steps[b]) + np.uint64(0x9E3779B97F4A7C15)))
        out[b] = float(h >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def _key_step(key, step, B):
    """(B,) contiguous keys and steps; arrays already so are passed on as they are (the
    per-step path: no broadcast)."""
    return batch_vector(key, np.uint64, B), batch_vector(step, np.int64, B)


def counter_normals(key: np.ndarray, step: np.ndarray, salt: int, n: int) -> np.ndarray:
    """Standard normals ``(B, n)``; row b depends on ``(key[b], step[b], salt)`` only.

    Args:
        key: (B,) uint64, one key per environment.
        step: (B,) int, the counter (e.g. the control step).
        salt: a channel constant (< 2**64).
        n: numbers per row.
    """
    B = np.shape(key)[0]
    keys, steps = _key_step(key, step, B)
    out = np.empty((B, n))
    threads_for(B)
    _normals(keys, steps, np.uint64(salt), out)
    return out


def counter_uniforms(key: np.ndarray, step: np.ndarray, salt: int) -> np.ndarray:
    """Uniforms in [0, 1) ``(B,)``; entry b depends on ``(key[b], step[b], salt)`` only."""
    B = np.shape(key)[0]
    keys, steps = _key_step(key, step, B)
    out = np.empty(B)
    threads_for(B)
    _uniforms(keys, steps, np.uint64(salt), out)
    return out


def _history_length(params: SensingParams, dt: float) -> int:
    return int(math.floor(params.mocap_latency / dt + 1e-9)) + 2


def sensing_initial(
    params: SensingParams, true_pos: np.ndarray, true_vel: np.ndarray, dt: float
) -> SensorState:
    """The sensor at the start of an episode: history filled with the start, no drift.

    Args:
        params: the sensing model.
        true_pos: (B, 3) m, world frame.
        true_vel: (B, 3) m/s, world frame.
        dt: control step, s.
    """
    true_pos = np.asarray(true_pos, dtype=np.float64)
    B = true_pos.shape[0]
    K = _history_length(params, dt)
    return SensorState(
        hist=np.repeat(true_pos[:, None, :], K, axis=1),
        obs_pos=true_pos.copy(),
        obs_vel=np.array(true_vel, dtype=np.float64, copy=True),
        age=np.zeros(B, dtype=np.int64),
        drift=np.zeros((B, 3)),
        cmd_buf=np.zeros((B, params.command_latency, 3)),
    )


def observe(
    params: SensingParams,
    state: SensorState,
    true_pos: np.ndarray,
    true_vel: np.ndarray,
    step: np.ndarray,
    key: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, SensorState]:
    """Measure the drone at control step ``step`` (pure: no argument is modified).

    Args:
        params: the sensing model.
        state: the sensor before this step.
        true_pos: (B, 3) m, the true position now, world frame.
        true_vel: (B, 3) m/s, the true velocity now, world frame.
        step: (B,) int, the control step (the noise counter).
        key: (B,) uint64, the environments' keys.
        dt: control step, s.

    Returns:
        ``(observed_pos (B, 3) m, observed_vel (B, 3) m/s, new_state)``.
    """
    true_pos = np.asarray(true_pos, dtype=np.float64)
    true_vel = np.asarray(true_vel, dtype=np.float64)
    hist = np.concatenate([true_pos[:, None, :], state.hist[:, :-1]], axis=1)
    mode = params.mode
    if mode is SensingMode.EXACT:
        pos, vel = true_pos.copy(), true_vel.copy()
        new = SensorState(hist, pos, vel, state.age, state.drift, state.cmd_buf)
        return pos.copy(), vel.copy(), new
    if mode is SensingMode.MOCAP:
        lag = params.mocap_latency / dt
        i0 = int(math.floor(lag + 1e-9))
        f = max(lag - i0, 0.0)
        delayed = hist[:, i0] if f < 1e-9 else (1.0 - f) * hist[:, i0] + f * hist[:, i0 + 1]
        fresh = delayed + params.mocap_sigma * counter_normals(key, step, _SALT_MOCAP, 3)
        lost = counter_uniforms(key, step, _SALT_DROPOUT) < params.mocap_dropout
        gap = (state.age + 1)[:, None] * dt
        fresh_vel = (fresh - state.obs_pos) / gap
        pos = np.where(lost[:, None], state.obs_pos, fresh)
        vel = np.where(lost[:, None], state.obs_vel, fresh_vel)
        age = np.where(lost, state.age + 1, 0)
        new = SensorState(hist, pos, vel, age, state.drift, state.cmd_buf)
        return pos.copy(), vel.copy(), new
    # onboard
    sigma = np.array([params.drift_h, params.drift_h, params.drift_v])
    drift = state.drift + sigma * math.sqrt(dt) * counter_normals(key, step, _SALT_DRIFT, 3)
    pos = true_pos + drift
    if params.velocity is VelocitySource.FLOW:
        vel = true_vel + params.flow_sigma * counter_normals(key, step, _SALT_FLOW, 3)
    else:
        vel = (pos - state.obs_pos) / dt
    new = SensorState(hist, pos, vel, state.age, drift, state.cmd_buf)
    return pos.copy(), vel.copy(), new


def observe_people(
    params: SensingParams, people_pos: np.ndarray, step: np.ndarray, key: np.ndarray
) -> np.ndarray:
    """People's positions as observed: white noise of ``people_sigma`` per axis.

    Args:
        params: the sensing model.
        people_pos: (B, P, D) m, world frame (D = 2 for the simulator's people, on the
            floor; 3 for points in space).
        step: (B,) int, the control step.
        key: (B,) uint64.

    Returns:
        (B, P, D) m, a new array.
    """
    people_pos = np.asarray(people_pos, dtype=np.float64)
    if params.people_sigma == 0.0:
        return people_pos.copy()
    B, P, D = people_pos.shape
    noise = counter_normals(key, step, _SALT_PEOPLE, D * P).reshape(B, P, D)
    return people_pos + params.people_sigma * noise


def delay_command(
    params: SensingParams, state: SensorState, command: np.ndarray
) -> tuple[np.ndarray, SensorState]:
    """The command the drone receives now: the one given ``command_latency`` steps ago.

    Args:
        params: the sensing model.
        state: its ``cmd_buf`` (B, N, 3) holds the last N commands, oldest first.
        command: (B, 3) m/s², the controller's command now.

    Returns:
        ``(delayed (B, 3), new_state)``; zero (hover) during the first N steps.
    """
    command = np.asarray(command, dtype=np.float64)
    if params.command_latency == 0:
        return command.copy(), state
    buf = state.cmd_buf
    delayed = buf[:, 0].copy()
    new_buf = np.concatenate([buf[:, 1:], command[:, None, :]], axis=1)
    new = SensorState(state.hist, state.obs_pos, state.obs_vel, state.age, state.drift, new_buf)
    return delayed, new
