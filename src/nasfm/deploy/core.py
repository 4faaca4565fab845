"""The transport-free controller core: timestamped observations in, a command out.

:class:`ControllerCore` runs the simulator's learned controller
(:class:`~nasfm.control.nasfm.NASFMController`: path predictor -> features -> policy ->
collision override, optionally the braking :class:`~nasfm.control.safety.SafetyFilter`) on the
latest observations of a real (or simulated) system, and owns the real-world concerns:

- **clean start**: :meth:`ControllerCore.command` returns ``None`` until the drone and every
  person of the environment file (companion and bots) have been observed once;
- **stale input**: an input older than ``max_age`` gives the hover command (zero acceleration,
  zero velocity setpoint: what the AR.Drone driver and the ideal point mass hold still on),
  never a last-known acceleration;
- **area constraint**: the bounds of the environment file (or ``CoreParams.bounds``) as six
  planes; a command that would carry the drone out of them within its stopping distance is
  braked (the rule of :mod:`nasfm.control.safety`, per axis);
- **command and velocity limits**: ``|a| <= a_max`` per axis, and the acceleration is cut so
  that the velocity setpoint ``v + a / rate`` stays within ``v_max``.

The path predictor sees the companion's track resampled at 30 Hz (its training rate) from the
observation stamps by linear interpolation, so the observation rate may be anything (mocap at
120 Hz, Gazebo at 1 kHz). With observations at exactly 30 Hz the numbers are those of the
simulator's controller (tested).

Units: s, m, m/s, m/s²; world frame, z up (REP 103). People are observed on the ground (x, y).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..config import FeatureParams, SimParams
from ..control.nasfm import NASFMController
from ..control.safety import SafetyFilter, SafetyParams
from ..perception.collision import CollisionDetector
from ..perception.predictor import ConstantVelocityPredictor
from ..sim.state import WorldBatch, from_specs
from ..world.spec import EnvSpec
from .runtime import ModelFiles

__all__ = ["Command", "ControllerCore", "CoreParams", "ResampledPathPredictor", "observed_world"]


class CoreParams(BaseModel):
    """Settings of the controller core (real-world concerns; the chain itself is the sim's)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_age: float = Field(0.25, gt=0, description="an input older than this is stale, s")
    rate: float = Field(30.0, gt=0, description="control rate the velocity setpoint assumes, Hz")
    a_max: float = Field(3.0, gt=0, description="acceleration command limit per axis, m/s²")
    v_max: float = Field(3.0, gt=0, description="velocity setpoint limit (norm), m/s")
    area: bool = Field(True, description="brake at the area's bounds (when it has bounds)")
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = Field(
        None, description="the area (min, max) m; default the environment file's bounds"
    )
    area_margin: float = Field(0.3, ge=0, description="distance kept from the bounds, m")
    area_decel: float = Field(2.0, gt=0, description="deceleration the area brake plans with")
    area_push: float = Field(1.0, ge=0, description="inward acceleration inside the margin")
    safety: bool = Field(False, description="add the braking safety filter (all surfaces)")


@dataclasses.dataclass(frozen=True)
class Command:
    """One command of the core.

    Attributes:
        stamp: s, the time it was computed for.
        accel: (3,) m/s², world frame: the acceleration setpoint.
        velocity: (3,) m/s, world frame: ``v + accel / rate`` (the AR.Drone interface).
        hover: True when it is the hover command (``reason`` says why).
        reason: ``"ok"`` or ``"stale: <input> (<age> s)"``.
        braked: the area constraint changed the command.
        override: the collision detector replaced the policy's command.
        predicted: (2,) m, the companion's predicted ground position (None when hovering).
    """

    stamp: float
    accel: np.ndarray
    velocity: np.ndarray
    hover: bool = False
    reason: str = "ok"
    braked: bool = False
    override: bool = False
    predicted: np.ndarray | None = None


def observed_world(
    static: WorldBatch,
    drone_pos: np.ndarray,
    drone_vel: np.ndarray,
    people_pos: np.ndarray,
    people_vel: np.ndarray,
    step: int,
) -> WorldBatch:
    """The B = 1 world the controller sees: the environment file's contents + observations.

    This is the one place the core touches :class:`~nasfm.sim.state.WorldBatch` (re-point it
    here when the world's layout changes).

    Args:
        static: ``from_specs([env])`` of the environment file (obstacles, bounds, masks).
        drone_pos, drone_vel: (3,) m, m/s.
        people_pos, people_vel: (P, 2) m, m/s; person 0 is the companion.
        step: the frame counter (the sim's predictor keys its history on it).
    """
    return static.replace(
        step=np.array([step], dtype=np.int64),
        drone_pos=np.asarray(drone_pos, dtype=np.float64).reshape(1, 3),
        drone_vel=np.asarray(drone_vel, dtype=np.float64).reshape(1, 3),
        people_pos=np.asarray(people_pos, dtype=np.float64)[None],
        people_vel=np.asarray(people_vel, dtype=np.float64)[None],
    )


class ResampledPathPredictor:
    """The learned path predictor on the companion's track resampled at 30 Hz.

    A :class:`~nasfm.perception.predictor.PathPredictor` for B = 1 whose history is fed by
    :meth:`add` (stamped positions at any rate) instead of the frames it is called in. Until the
    track spans ``window`` frames it predicts constant velocity, as the simulator's
    :class:`~nasfm.perception.predictor.LearnedPathPredictor` does.

    Args:
        model: a predictor model (``predict((N, window)) -> (N, 1)`` m, any backend), whose
            metadata names ``dataset.window`` and ``dataset.horizon_frames``.
    """

    def __init__(self, model, dt: float = SimParams().dt) -> None:
        self.model = model
        self.dt = dt  # s, the frame time of the model's training data
        dataset = model.metadata.get("dataset", {})
        self.window = int(dataset.get("window", len(model.feature_names)))
        self.horizon = int(dataset.get("horizon_frames", 30)) * dt
        self._track: collections.deque[tuple[float, float, float]] = collections.deque()

    def reset(self, world: WorldBatch | None = None) -> None:
        self._track.clear()

    def add(self, stamp: float, xy: np.ndarray) -> None:
        """Record the companion at ``stamp`` s (older or repeated stamps are ignored)."""
        if self._track and stamp <= self._track[-1][0]:
            return
        self._track.append((float(stamp), float(xy[0]), float(xy[1])))
        keep = stamp - (self.window + 2) * self.dt
        while len(self._track) > 2 and self._track[1][0] <= keep:
            self._track.popleft()

    def predict(self, world: WorldBatch) -> np.ndarray:
        """(1, 2) m: the companion's ground position ``horizon`` s ahead."""
        pos = np.asarray(world.companion_pos, dtype=np.float64)
        out = pos + np.asarray(world.companion_vel, dtype=np.float64) * self.horizon
        if len(self._track) < 2:
            return out
        track = np.array(self._track)
        last = track[-1, 0]
        if last - track[0, 0] < self.window * self.dt - 1e-6:
            return out
        t = last - self.dt * np.arange(self.window, -1, -1)
        xs = np.interp(t, track[:, 0], track[:, 1])
        ys = np.interp(t, track[:, 0], track[:, 2])
        inc = np.stack([np.diff(xs), np.diff(ys)])  # (2, window): x row, y row
        disp = np.asarray(self.model.predict(inc), dtype=np.float64).reshape(2)
        return track[-1, 1:][None, :] + disp[None, :]


class _Memo:
    """A path predictor that keeps its last output (for the markers)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.last = np.full((1, 2), np.nan)

    def reset(self, world: WorldBatch) -> None:
        self.inner.reset(world)

    def predict(self, world: WorldBatch) -> np.ndarray:
        self.last = self.inner.predict(world)
        return self.last


def _area_brake(pos, vel, accel, lo, hi, p: CoreParams, dt: float) -> tuple[np.ndarray, bool]:
    """``accel`` (3,) with each axis raised to the braking the six bound planes ask for."""
    out = accel.copy()
    braked = False
    for sign, face in ((1.0, lo), (-1.0, hi)):  # +1: the min plane (inward normal +e_i)
        clear = sign * (pos - face) - p.area_margin
        v_n = -sign * vel  # speed toward the plane
        stop = v_n * v_n / (2.0 * np.maximum(clear - v_n * dt, 1e-3))
        need = np.where(clear <= 1e-3, p.area_push + np.maximum(v_n, 0.0) / dt,
                        np.where(v_n > 0.0, stop, 0.0))  # fmt: skip
        active = (need > 0.5 * p.area_decel) | (clear <= 1e-3)
        want = np.where(active, sign * need, 0.0)
        raise_ = active & (sign * out < need)
        braked |= bool(raise_.any())
        out = np.where(raise_, want, out)
    return out, braked


class ControllerCore:
    """The learned controller on timestamped observations (see the module docstring).

    Args:
        env: the environment file (static obstacles, bounds, the number of bots).
        models: the policy, path predictor and collision detector (ONNX or numpy backends).
        params: the core's real-world settings.
        features: force-feature parameters (those the models were trained with).
        sim: the drone's limits the chain clips to (as in the simulator).
    """

    def __init__(
        self,
        env: EnvSpec,
        models: ModelFiles,
        params: CoreParams | None = None,
        features: FeatureParams | None = None,
        sim: SimParams | None = None,
    ) -> None:
        self.env = env
        self.params = params or CoreParams()
        self.static = from_specs([env])
        self.people = 1 + len(env.bots)
        self.predictor = None
        if models.predictor is not None:
            self.predictor = ResampledPathPredictor(models.predictor)
        self._memo = _Memo(self.predictor or ConstantVelocityPredictor())
        detector = None if models.detector is None else CollisionDetector(models.detector)
        self.controller = NASFMController(models.policy, self._memo, detector, features, sim)
        self.safety = None
        if self.params.safety:
            self.safety = SafetyFilter(self.controller, SafetyParams(), sim)
        b = self.params.bounds or (env.bounds and (env.bounds.min, env.bounds.max))
        self.bounds = None if b is None or not self.params.area else np.array(b, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget every observation (the next command waits for all inputs again)."""
        self._drone_stamp = np.nan
        self._drone = np.zeros((2, 3))  # position, velocity
        self._stamps = np.full(self.people, np.nan)
        self._people = np.zeros((2, self.people, 2))  # positions, velocities
        self._step = 0
        if self.predictor is not None:
            self.predictor.reset()
        self.controller.overrides = 0

    def observe_drone(self, stamp: float, position, velocity) -> None:
        """The drone's odometry at ``stamp`` s: position (3,) m, velocity (3,) m/s, world."""
        self._drone_stamp = float(stamp)
        self._drone[0] = position
        self._drone[1] = velocity

    def observe_person(self, index: int, stamp: float, position, velocity) -> None:
        """Person ``index`` (0 companion, 1.. bots) at ``stamp`` s: (x, y[, z]) m and m/s."""
        if not 0 <= index < self.people:
            raise ValueError(f"person {index}: the environment has persons 0..{self.people - 1}")
        self._stamps[index] = float(stamp)
        self._people[0, index] = np.asarray(position, dtype=np.float64)[:2]
        self._people[1, index] = np.asarray(velocity, dtype=np.float64)[:2]
        if index == 0 and self.predictor is not None:
            self.predictor.add(stamp, self._people[0, 0])

    @property
    def drone_position(self) -> np.ndarray:
        """(3,) m, the drone's last observed position."""
        return self._drone[0].copy()

    @property
    def ready(self) -> bool:
        """Every input has arrived at least once."""
        return bool(np.isfinite(self._drone_stamp) and np.isfinite(self._stamps).all())

    def hover(self, now: float, reason: str) -> Command:
        """The hover command: zero acceleration and zero velocity setpoint."""
        return Command(float(now), np.zeros(3), np.zeros(3), hover=True, reason=reason)

    def _stale(self, now: float) -> str | None:
        ages = now - np.concatenate([[self._drone_stamp], self._stamps])
        worst = int(np.argmax(ages))
        if ages[worst] <= self.params.max_age:
            return None
        name = "drone" if worst == 0 else ("companion" if worst == 1 else f"bot {worst - 1}")
        return f"stale: {name} ({ages[worst]:.3f} s)"

    def command(self, now: float) -> Command | None:
        """The command at time ``now`` s (None before every input has arrived)."""
        if not self.ready:
            return None
        stale = self._stale(now)
        if stale is not None:
            return self.hover(now, stale)
        p = self.params
        world = observed_world(self.static, self._drone[0], self._drone[1],
                               self._people[0], self._people[1], self._step)  # fmt: skip
        self._step += 1
        before = self.controller.overrides
        accel = np.asarray(self.controller.act(world), dtype=np.float64)
        if self.safety is not None:
            accel = self.safety.filter(world, accel)
        accel = accel[0]
        dt = 1.0 / p.rate
        pos, vel = self._drone
        braked = False
        if self.bounds is not None:
            accel, braked = _area_brake(pos, vel, accel, self.bounds[0], self.bounds[1], p, dt)
        accel = np.clip(accel, -p.a_max, p.a_max)
        v_next = vel + accel * dt
        speed = float(np.linalg.norm(v_next))
        if speed > p.v_max:
            v_next *= p.v_max / speed
            accel = np.clip((v_next - vel) / dt, -p.a_max, p.a_max)
        return Command(
            float(now),
            accel,
            vel + accel * dt,
            braked=braked,
            override=self.controller.overrides > before,
            predicted=self._memo.last[0],
        )
