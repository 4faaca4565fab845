"""The transport-free controller core: timestamped observations in, a command that is never bad out.

:class:`ControllerCore` runs the simulator's learned controller
(:class:`~nasfm.control.nasfm.NASFMController`: path predictor -> features -> policy ->
collision override, optionally the braking :class:`~nasfm.control.safety.SafetyFilter`) on the
latest observations of a real (or simulated) system. Every node (ROS 1's
:mod:`~nasfm.deploy.ros_controller`, or any other transport) is wiring around four calls:
:meth:`~ControllerCore.observe_drone` / :meth:`~ControllerCore.observe_person` for each
message, :meth:`~ControllerCore.command` for the command to publish,
:meth:`~ControllerCore.watchdog` on a timer, :meth:`~ControllerCore.pause`; then
:meth:`~ControllerCore.pop_reports` for the lines to log and publish on a status topic.

The core owns the real-world concerns, and **every command it returns is finite and within the
vehicle's limits** (``SimParams.a_max`` per axis, ``SimParams.v_max`` for the velocity
setpoint), whatever it is given:

- **inputs checked** (:mod:`~nasfm.deploy.guard`): a finite stamp in ``[0, 2^32]`` s, later
  than the input's last one; the right frame; finite position, velocity and orientation within
  ``max_distance`` / ``max_speed``. A refused message is not used, and until the next good one
  of that input the core commands **hover** (zero acceleration, zero velocity setpoint);
- **stale input**: an input older than ``max_age`` (0.08 s: one lost frame at 30 Hz is
  tolerated, two are not) by the stamps (:meth:`~ControllerCore.command`) or by the caller's
  clock (:meth:`~ControllerCore.watchdog`, whose timer then hovers within ``max_age`` plus one
  timer period: within 0.1 s at 100 Hz), or stamped ahead of the command's time by more than
  ``max_age``, gives hover;
- **clean start**: hover until the drone and every person of the environment file (companion
  and bots) have been observed;
- **sensed inputs** (``sensed``, :mod:`.sensed`): obstacles from range scans
  (:meth:`~ControllerCore.observe_scan`) instead of the file's, bots from detections
  (:meth:`~ControllerCore.observe_people`) instead of their odometry; each checked, each an
  input that must have arrived and be fresh (its own ``max_age``), else hover;
- **pause**: hover while paused;
- **models**: each model's every output is checked (finite, the right shape); a failure of the
  chain gives hover; the models are checked at construction (:meth:`~nasfm.learn.modelset.
  ModelSet.check`);
- **area** (the environment file's bounds or ``CoreParams.bounds``): inside, a command that
  would carry the drone out of them within its stopping distance is braked (the rule of
  :mod:`nasfm.control.safety`, per axis); outside them (the geofence), the command flies the
  drone back in at ``return_speed``, and says so;
- **limits**: ``|a| <= a_max`` per axis, the acceleration cut so that ``v + a / rate`` stays
  within ``v_max``, and the velocity setpoint within ``v_max``; a command that still fails the
  last check is replaced by hover.

Each cause (``"<source>: <check>"``) is said once, in one line, and again at most every
``report_period`` s (:class:`~nasfm.deploy.guard.Reporter`); :attr:`ControllerCore.status` is
the state of the last command (``ok``, ``hover: <why>``, ``return: <why>``).

The path predictor sees the companion's track resampled at 30 Hz (its training rate) from the
observation stamps by linear interpolation, so the observation rate may be anything (mocap at
120 Hz, Gazebo at 1 kHz). With good observations at exactly 30 Hz the numbers are those of the
simulator's controller (tested).

Units: s, m, m/s, m/s²; world frame, z up (REP 103); the body frame x forward, y left, z up.
People are observed on the ground (x, y).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..config import FeatureParams, SimParams
from ..control.nasfm import NASFMController
from ..control.safety import SafetyFilter, SafetyParams
from ..learn.modelcheck import OUTPUTS
from ..learn.modelset import ModelSet
from ..perception.collision import CollisionDetector
from ..perception.predictor import ConstantVelocityPredictor
from ..sim.state import from_specs
from ..world.spec import EnvSpec
from .chain import (
    CheckedModel,
    Command,
    CoreParams,
    Memo,
    OutputFault,
    ResampledPathPredictor,
    area_brake,
    body_velocity,
    clip_norm,
    limits_fault,
    observed_world,
    return_setpoint,
)
from .guard import (
    Fault,
    Reporter,
    StampOrder,
    check_frame,
    check_orientation,
    check_stamp,
    check_vector,
)
from .sensed import SensedInputs

__all__ = ["Command", "ControllerCore", "CoreParams", "ResampledPathPredictor", "observed_world"]


class ControllerCore:
    """The learned controller on timestamped observations (see the module docstring).

    Args:
        env: the environment file (static obstacles, bounds, the number of bots).
        models: the policy, path predictor and collision detector (ONNX or numpy backends).
        params: the core's real-world settings.
        features: force-feature parameters (those the models were trained with).
        sim: the vehicle's limits (``a_max``, ``v_max``), as in the simulator.
        clock: s, monotonic: the time of arrival of each input (for :meth:`watchdog`) and of
            the reports' rate limit (a fake clock in tests).

    Raises:
        ValueError: a model the controller cannot run (one line naming it and the reason).
    """

    def __init__(
        self,
        env: EnvSpec,
        models: ModelSet,
        params: CoreParams | None = None,
        features: FeatureParams | None = None,
        sim: SimParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        sensed: SensedInputs | None = None,
    ) -> None:
        models.check()
        self.env = env
        self.params = params or CoreParams()
        self.sim = sim or SimParams()
        self.clock = clock
        self.sensed = sensed
        sensed_names = () if sensed is None else sensed.names
        if "people" in sensed_names:  # the bots are detected, not observed by their odometry
            env = env.model_copy(update={"bots": []})
        self.static = from_specs([env])
        self.people = 1 + len(env.bots)
        self.names = ("drone", "companion", *(f"bot {i}" for i in range(1, self.people)),
                      *sensed_names)  # fmt: skip
        self._max_ages = np.full(len(self.names), self.params.max_age)
        if sensed is not None:
            self._max_ages[len(self.names) - len(sensed_names) :] = sensed.max_ages
        self.predictor = None
        if models.predictor is not None:
            predictor = CheckedModel(models.predictor, "predictor", OUTPUTS["predictor"])
            self.predictor = ResampledPathPredictor(predictor)
        self._memo = Memo(self.predictor or ConstantVelocityPredictor())
        detector = None
        if models.detector is not None:
            detector = CollisionDetector(CheckedModel(models.detector, "detector", 1))
        policy = CheckedModel(models.policy, "policy", OUTPUTS["policy"])
        self.controller = NASFMController(policy, self._memo, detector, features, self.sim)
        self.safety = None
        if self.params.safety:
            self.safety = SafetyFilter(self.controller, SafetyParams(), self.sim)
        b = self.params.bounds or (env.bounds and (env.bounds.min, env.bounds.max))
        self.bounds = None if b is None or not self.params.area else np.array(b, dtype=np.float64)
        self.reporter = Reporter(self.params.report_period, clock)
        self.paused = False
        self.status = "waiting"
        self.reset()

    def reset(self) -> None:
        """Forget every observation (the next commands hover until all inputs arrive again)."""
        n = len(self.names)
        self._stamps = np.full(n, np.nan)  # s, the accepted stamp of each input
        self._received = np.full(n, np.nan)  # s of self.clock, when it was accepted
        self._faults: list[Fault | None] = [None] * n  # the refusal of each input's last message
        self._order = [StampOrder(name, self.params.restart_after) for name in self.names]
        self._now = StampOrder("clock", self.params.restart_after, strict=False)
        self._last_now = 0.0  # s, the latest valid command time (the stamp of a hover)
        self._last_hover = -math.inf  # s of self.clock, when the latest hover was given
        self._drone = np.zeros((2, 3))  # position, velocity
        self._yaw = 0.0
        self._people = np.zeros((2, self.people, 2))  # positions, velocities
        self._step = 0
        if self.sensed is not None:
            self.sensed.reset()
        if self.predictor is not None:
            self.predictor.reset()
        self.controller.overrides = 0

    # --- inputs
    def _accept(self, slot: int, stamp: float, fault: Fault | None) -> Fault | None:
        """Record a message of input ``slot`` whose fields passed (``fault`` None) or not."""
        if fault is None:
            fault, note = self._order[slot].check(stamp)
            if note is not None:
                self.reporter.event(note)
        self._faults[slot] = fault
        if fault is not None:
            self.reporter.event(fault, "refused: ")
            return fault
        self._stamps[slot] = stamp
        self._received[slot] = self.clock()
        return None

    def observe_drone(
        self, stamp: float, position, velocity, orientation=None, frame: str | None = None
    ) -> Fault | None:
        """The drone's odometry at ``stamp`` s: position (3,) m, velocity (3,) m/s (world),
        orientation (x, y, z, w) (None: yaw 0), ``frame`` its frame's name (None: not checked).

        Returns:
            None, or the :class:`~nasfm.deploy.guard.Fault` that refused the message.
        """
        p = self.params
        t, fault = check_stamp("drone", stamp)
        fault = fault or check_frame("drone", frame, p.frame)
        pos, bad = check_vector("drone", "position", position, 3, p.max_distance, "m")
        fault = fault or bad
        vel, bad = check_vector("drone", "velocity", velocity, 3, p.max_speed, "m/s")
        fault = fault or bad
        yaw = 0.0
        if orientation is not None:
            yaw, bad = check_orientation("drone", orientation)
            fault = fault or bad
        if self._accept(0, t, fault) is not None:
            return self._faults[0]
        self._drone[0], self._drone[1], self._yaw = pos, vel, yaw
        return None

    def observe_person(
        self, index: int, stamp: float, position, velocity, frame: str | None = None
    ) -> Fault | None:
        """Person ``index`` (0 companion, 1.. bots) at ``stamp`` s: (x, y[, z]) m and m/s.

        Returns:
            None, or the :class:`~nasfm.deploy.guard.Fault` that refused the message.

        Raises:
            ValueError: ``index`` is not a person of the environment (a wiring error).
        """
        if not 0 <= index < self.people:
            raise ValueError(f"person {index}: the environment has persons 0..{self.people - 1}")
        p, name, slot = self.params, self.names[1 + index], 1 + index
        t, fault = check_stamp(name, stamp)
        fault = fault or check_frame(name, frame, p.frame)
        pos, bad = check_vector(name, "position", position, 2, p.max_distance, "m")
        fault = fault or bad
        vel, bad = check_vector(name, "velocity", velocity, 2, p.max_speed, "m/s")
        fault = fault or bad
        if self._accept(slot, t, fault) is not None:
            return self._faults[slot]
        self._people[0, index], self._people[1, index] = pos, vel
        if index == 0 and self.predictor is not None:
            self.predictor.add(t, pos)
        return None

    def _observed(self, name: str, stamp, fault: Fault | None) -> Fault | None:
        """Record a sensed input's message (checked by :attr:`sensed`): refused or fresh."""
        slot = self.names.index(name)
        self._faults[slot] = fault
        if fault is not None:
            self.reporter.event(fault, "refused: ")
            return fault
        self._stamps[slot] = float(stamp)
        self._received[slot] = self.clock()
        return None

    def observe_scan(self, stamp: float, points, frame: str | None = None) -> Fault | None:
        """A range scan's returns (R, 3) m in the drone's body frame at ``stamp`` s, placed at
        the drone's last accepted pose (with ``sensed`` obstacles; see :mod:`.sensed`)."""
        fault = self.sensed.observe_scan(stamp, points, self._drone[0], self._yaw, frame)
        return self._observed("scan", stamp, fault)

    def observe_people(self, stamp: float, positions, frame: str | None = None) -> Fault | None:
        """People detected at ground ``positions`` (N, 2) m at ``stamp`` s, world frame (with
        ``sensed`` people; see :mod:`.sensed`)."""
        fault = self.sensed.observe_people(stamp, positions, self._drone[0], frame,
                                           self.params.frame)  # fmt: skip
        return self._observed("people", stamp, fault)

    # --- state
    @property
    def drone_position(self) -> np.ndarray:
        """(3,) m, the drone's last accepted position."""
        return self._drone[0].copy()

    @property
    def stamps(self) -> np.ndarray:
        """(1 + people,) s: the accepted stamp of the drone, the companion, the bots (NaN:
        none yet); the sensed inputs' are not among them."""
        return self._stamps[: 1 + self.people].copy()

    @property
    def refused(self) -> bool:
        """The last message of some input was refused (the commands hover until it is good)."""
        return any(f is not None for f in self._faults)

    @property
    def ready(self) -> bool:
        """Every input has arrived at least once."""
        return bool(np.isfinite(self._stamps).all())

    def pop_reports(self) -> list[str]:
        """The lines to log and publish since the last call (once per cause, rate-limited)."""
        return self.reporter.pop()

    # --- commands
    def hover(self, now: float, fault: Fault) -> Command:
        """The hover command (zero acceleration, zero velocity setpoint), for ``fault``."""
        stamp = float(now) if math.isfinite(now) and now >= 0.0 else self._last_now
        self.reporter.state(fault, "hover: ")
        self.status = "hover: " + fault.text
        self._last_hover = self.clock()
        zero = np.zeros(3)
        return Command(stamp, zero, zero.copy(), zero.copy(), hover=True, reason=fault.text)

    def pause(self, paused: bool) -> Command | None:
        """Pause (the commands hover until resumed: the hover to publish now) or resume."""
        self.paused = bool(paused)
        return self.hover(self._last_now, Fault("paused", "paused")) if self.paused else None

    def _before(self, now: float) -> Fault | None:
        """Why the command at ``now`` must hover before the chain runs (None: it may run)."""
        if self.paused:
            return Fault("paused", "paused")
        fault = next((f for f in self._faults if f is not None), None)
        if fault is not None:
            return fault
        if not self.ready:
            missing = [n for n, t in zip(self.names, self._stamps, strict=True) if np.isnan(t)]
            return Fault("waiting", f"waiting for: {', '.join(missing)}")
        t, fault = check_stamp("clock", now)
        if fault is not None:
            return fault
        fault, note = self._now.check(t)  # the same time twice is fine, an older one is not
        if note is not None:
            self.reporter.event(note)
        if fault is not None:
            return fault
        self._last_now = t
        ages = t - self._stamps
        worst = int(np.argmax(ages - self._max_ages))
        if ages[worst] > self._max_ages[worst]:
            name = self.names[worst]
            return Fault(f"stale: {name}", f"stale: {name} ({ages[worst]:.3f} s)")
        first = int(np.argmin(ages))
        if ages[first] < -self.params.max_age:
            name = self.names[first]
            text = (
                f"{name}: stamp {self._stamps[first]:.3f} s is {-ages[first]:.3f} s ahead of "
                f"the clock ({t:.3f} s)"
            )
            return Fault(f"{name}: ahead", text)
        return None

    def command(self, now: float | None = None) -> Command:
        """The command at time ``now`` s (default: the drone's latest stamp); always finite and
        within the vehicle's limits (hover when anything is wrong, ``reason`` says why)."""
        try:
            now = float(self._stamps[0] if now is None else now)
        except (TypeError, ValueError):
            now = math.nan
        fault = self._before(now)
        if fault is not None:
            return self.hover(now, fault)
        try:
            cmd = self._fly(now)
        except OutputFault as exc:
            return self.hover(now, exc.fault)
        except Exception as exc:  # the last line of defence: any failure of the chain hovers
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            return self.hover(now, Fault("core: error", f"core: {type(exc).__name__} {first}"))
        fault = limits_fault(cmd, self.sim)
        if fault is not None:
            return self.hover(now, fault)
        if not cmd.returning:
            self.reporter.state(None, "")
            self.status = "ok"
        return cmd

    def watchdog(self) -> Command | None:
        """The hover command when an input that has arrived has not arrived again for
        ``max_age`` s of the clock (and at most one per control period while that lasts);
        None otherwise. Call it on a timer: the hover comes within ``max_age`` + its period."""
        now = self.clock()
        seen = np.isfinite(self._received)
        if not seen.any():
            return None
        ages = np.where(seen, now - self._received, -np.inf)
        worst = int(np.argmax(ages - self._max_ages))
        if ages[worst] <= self._max_ages[worst] or now - self._last_hover < 1 / self.params.rate:
            return None
        name = self.names[worst]
        text = f"lost: no {name} input for {ages[worst]:.3f} s"
        return self.hover(self._last_now, Fault(f"lost: {name}", text))

    def _return(self, now: float, pos: np.ndarray, vel: np.ndarray) -> Command | None:
        """Outside the area: the command back in, said (None: inside)."""
        back = return_setpoint(pos, vel, self.bounds, self.params, self.sim)
        if back is None:
            return None
        accel, v_sp, fault = back
        self.reporter.state(fault, "return: ")
        self.status = "return: " + fault.text
        body = body_velocity(v_sp, self._yaw)
        return Command(float(now), accel, v_sp, body, reason=fault.text, returning=True)

    def _fly(self, now: float) -> Command:
        p, sim = self.params, self.sim
        pos, vel = self._drone
        if self.bounds is not None:
            back = self._return(now, pos, vel)
            if back is not None:
                return back
        people = self._people
        world = observed_world(self.static, pos, vel, people[0], people[1], self._step)
        if self.sensed is not None:
            world = self.sensed.world(world, now)
        self._step += 1
        before = self.controller.overrides
        accel = np.asarray(self.controller.act(world), dtype=np.float64)
        if self.safety is not None:
            accel = self.safety.filter(world, accel)
        accel = np.asarray(accel, dtype=np.float64)[0]
        if not np.isfinite(accel).all():
            raise OutputFault(Fault("chain: not finite", f"chain: command {accel} is not finite"))
        dt = 1.0 / p.rate
        braked = False
        if self.bounds is not None:
            accel, braked = area_brake(pos, vel, accel, self.bounds[0], self.bounds[1], p, dt)
        accel = np.clip(accel, -sim.a_max, sim.a_max)
        v_next = vel + accel * dt
        speed = float(np.linalg.norm(v_next))
        if speed > sim.v_max:
            v_next *= sim.v_max / speed
            accel = np.clip((v_next - vel) / dt, -sim.a_max, sim.a_max)
        velocity = clip_norm(vel + accel * dt, sim.v_max)
        return Command(
            float(now),
            accel,
            velocity,
            body_velocity(velocity, self._yaw),
            braked=braked,
            override=self.controller.overrides > before,
            predicted=self._memo.last[0].copy(),
        )
