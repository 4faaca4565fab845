"""The controller core's parts: its settings and command, the observed world, the resampled path
predictor, the models' output checks, the area brake, the geofence return and the last check
of every command (used by :class:`~nasfm.deploy.core.ControllerCore`).

Units: s, m, m/s, m/s²; world frame, z up (REP 103).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

import numpy as np
from pydantic import Field

from ..config import CONTROL_RATE, Frozen, SimParams
from ..perception.predictor import PathModel
from ..sim.state import WorldBatch
from .guard import Fault

__all__ = [
    "CheckedModel",
    "Command",
    "CoreParams",
    "Memo",
    "OutputFault",
    "ResampledPathPredictor",
    "area_brake",
    "body_velocity",
    "clip_norm",
    "limits_fault",
    "observed_world",
    "return_setpoint",
]


class CoreParams(Frozen):
    """Settings of the controller core (real-world concerns; the chain itself is the sim's;
    the vehicle's limits are ``SimParams``')."""

    max_age: float = Field(0.08, gt=0, description="an input older than this is stale, s")
    rate: float = Field(CONTROL_RATE, gt=0, description="control rate of the setpoint, Hz")
    frame: str | None = Field("world", description="the inputs' frame (None: not checked)")
    max_distance: float = Field(1000.0, gt=0, description="farther from the origin: refused, m")
    max_speed: float = Field(15.0, gt=0, description="faster (any agent): refused, m/s")
    restart_after: float = Field(
        1.0, gt=0, description="s of in-order stamps behind the newest: a restarted clock"
    )
    report_period: float = Field(2.0, gt=0, description="a cause is said at most this often, s")
    area: bool = Field(True, description="brake at the area's bounds (when it has bounds)")
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = Field(
        None, description="the area (min, max) m; default the environment file's bounds"
    )
    area_margin: float = Field(0.3, ge=0, description="distance kept from the bounds, m")
    area_decel: float = Field(2.0, gt=0, description="deceleration the area brake plans with")
    area_push: float = Field(1.0, ge=0, description="inward acceleration inside the margin")
    return_speed: float = Field(0.5, gt=0, description="speed back into the area, m/s")
    safety: bool = Field(False, description="add the braking safety filter (all surfaces)")


@dataclasses.dataclass(frozen=True)
class Command:
    """One command of the core (finite, within the vehicle's limits).

    Attributes:
        stamp: s, the time it was computed for.
        accel: (3,) m/s², world frame: the acceleration setpoint.
        velocity: (3,) m/s, world frame: ``v + accel / rate`` (the AR.Drone interface).
        body_velocity: (3,) m/s, ``velocity`` in the drone's body frame (its observed yaw).
        hover: True when it is the hover command (``reason`` says why).
        reason: ``"ok"`` or why it is not the policy's command (one line).
        braked: the area constraint changed the command.
        returning: the drone is outside the area and the command flies it back.
        override: the collision detector replaced the policy's command.
        predicted: (2,) m, the companion's predicted ground position (None when hovering).
    """

    stamp: float
    accel: np.ndarray
    velocity: np.ndarray
    body_velocity: np.ndarray
    hover: bool = False
    reason: str = "ok"
    braked: bool = False
    returning: bool = False
    override: bool = False
    predicted: np.ndarray | None = None


def body_velocity(velocity: np.ndarray, yaw: float) -> np.ndarray:
    """(3,) ``velocity`` (world) in the body frame of a drone at ``yaw`` rad."""
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy, vz = velocity
    return np.array([c * vx + s * vy, -s * vx + c * vy, vz])


def clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to norm ``limit`` if longer."""
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


class OutputFault(Exception):
    """A model or the chain gave an output the core must not pass on (``fault`` says which)."""

    def __init__(self, fault: Fault) -> None:
        super().__init__(fault.text)
        self.fault = fault


def _fmt(values: np.ndarray) -> str:
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    more = ", ..." if flat.size > 6 else ""
    return "(" + ", ".join(f"{v:.4g}" for v in flat[:6]) + more + ")"


class CheckedModel:
    """A model whose every output is checked: finite and ``(N, outputs)`` (probabilities in
    [0, 1] for a classifier); anything else raises :class:`OutputFault`. Every other attribute
    is the model's.

    Args:
        model: the model (``predict``, ``predict_proba``, ``stem``, ...).
        role: ``policy``, ``predictor`` or ``detector``, for the faults.
        outputs: values per input row of ``predict``.
    """

    def __init__(self, model: Any, role: str, outputs: int) -> None:
        self.__dict__.update(model=model, role=role, outputs=outputs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["model"], name)

    def _fault(self, check: str, text: str) -> OutputFault:
        return OutputFault(Fault(f"{self.role}: {check}", f"{self.role} {self.model.stem}: {text}"))

    def _rows(self, X) -> int:
        shape = np.shape(X)
        return int(shape[0]) if len(shape) == 2 else 1

    def predict(self, X) -> np.ndarray:
        out = np.asarray(self.model.predict(X), dtype=np.float64)
        want = (self._rows(X), self.outputs)
        if out.shape != want:
            raise self._fault("shape", f"gives shape {out.shape}, expected {want}")
        if not np.isfinite(out).all():
            raise self._fault("not finite", f"output {_fmt(out)} is not finite")
        return out

    def predict_proba(self, X) -> np.ndarray:
        out = np.asarray(self.model.predict_proba(X), dtype=np.float64)
        if out.shape != (self._rows(X),):
            raise self._fault("shape", f"gives shape {out.shape}, expected ({self._rows(X)},)")
        if not (np.isfinite(out) & (out >= 0.0) & (out <= 1.0)).all():
            raise self._fault("not finite", f"probability {_fmt(out)} is not in [0, 1]")
        return out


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
    :class:`~nasfm.perception.predictor.LearnedPathPredictor` does; the model's output goes
    through :class:`~nasfm.perception.predictor.PathModel`, as there (a model shrunk toward
    constant velocity, metadata ``cv_blend``, predicts the same blend).

    Args:
        model: a predictor model (``predict((N, window)) -> (N, 1)`` m, any backend), whose
            metadata names ``dataset.window``, ``dataset.horizon_frames`` and ``dataset.dt``
            (the frame time of its training data; default the simulator's), as the
            simulator's predictor reads them.
    """

    def __init__(self, model) -> None:
        self.model = model
        self.path = PathModel(model)  # the window, the horizon, the blend: the simulator's
        self.dt = self.path.dt  # s, between the frames it learned
        self.window = self.path.window
        self.horizon = self.path.horizon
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
        disp = np.asarray(self.path.predict(inc), dtype=np.float64).reshape(2)
        return track[-1, 1:][None, :] + disp[None, :]


class Memo:
    """A path predictor that keeps its last output (for the markers) and refuses a prediction
    that is not finite (:class:`OutputFault`)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.last = np.full((1, 2), np.nan)

    def reset(self, world: WorldBatch) -> None:
        self.inner.reset(world)

    def predict(self, world: WorldBatch) -> np.ndarray:
        self.last = np.asarray(self.inner.predict(world), dtype=np.float64)
        if self.last.shape != (1, 2) or not np.isfinite(self.last).all():
            text = f"predictor: the companion's predicted position {_fmt(self.last)} is not finite"
            raise OutputFault(Fault("predictor: not finite", text))
        return self.last


def area_brake(pos, vel, accel, lo, hi, p, dt: float) -> tuple[np.ndarray, bool]:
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


def return_setpoint(
    pos: np.ndarray, vel: np.ndarray, bounds: np.ndarray, p: CoreParams, sim: SimParams
) -> tuple[np.ndarray, np.ndarray, Fault] | None:
    """Outside the area ``bounds`` (2, 3): (acceleration, velocity setpoint, the fault saying
    so) that fly the drone back in at ``return_speed`` along each axis it is out on; None
    inside."""
    lo, hi = bounds
    below, above = pos < lo, pos > hi
    if not (below.any() or above.any()):
        return None
    parts = [f"{'xyz'[i]} {pos[i]:.2f} m < {lo[i]:.2f} m" for i in np.flatnonzero(below)]
    parts += [f"{'xyz'[i]} {pos[i]:.2f} m > {hi[i]:.2f} m" for i in np.flatnonzero(above)]
    speed = min(p.return_speed, sim.v_max)
    v_sp = clip_norm(speed * (below.astype(float) - above.astype(float)), speed)
    accel = np.clip((v_sp - vel) * p.rate, -sim.a_max, sim.a_max)
    text = f"geofence: the drone is outside the area ({', '.join(parts)}): returning"
    return accel, v_sp, Fault("geofence", f"{text} at {speed:g} m/s")


def limits_fault(cmd: Command, sim: SimParams, tol: float = 1e-9) -> Fault | None:
    """The last check of every command that leaves the core: finite, ``|a| <= a_max`` per
    axis, both velocity setpoints within ``v_max`` (None: it may leave)."""
    values = np.concatenate([cmd.accel, cmd.velocity, cmd.body_velocity])
    if (
        np.isfinite(values).all()
        and np.abs(cmd.accel).max() <= sim.a_max + tol
        and np.linalg.norm(cmd.velocity) <= sim.v_max + tol
        and np.linalg.norm(cmd.body_velocity) <= sim.v_max + tol
    ):
        return None
    text = f"core: command {values[:3]} m/s², {values[3:6]} m/s is beyond the vehicle's limits"
    return Fault("core: limits", text)
