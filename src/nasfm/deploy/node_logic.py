"""What the ROS nodes do, transport-free: the ROS 1 and ROS 2 nodes are wiring around this.

- :func:`controller_core`: the models and :class:`~nasfm.deploy.core.ControllerCore` a
  controller node runs, from its parameters (:data:`~nasfm.deploy.node_params.
  CONTROLLER_PARAMS`);
- :class:`ControllerLoop`: what the controller node does with each message (odometry, pause,
  the watchdog's tick): which command to publish now, if any, and when markers are due;
- :class:`SimLoop`: the simulator node's episode (odometry of each frame out, one command in,
  the step; lockstep or real time) and its summary line;
- :func:`controller_rows`, :func:`sim_rows`: what each node says it runs at start-up
  (:func:`~nasfm.deploy.node_params.startup_lines`).

Units: s, m, m/s, m/s²; world frame z up (REP 103); the body frame x forward, y left, z up.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..config import SimParams
from ..episodes.store import episode_summary
from ..learn.modelset import ModelSet, find_model
from ..sim.conditions import Conditions, Disturbances
from ..sim.engine import step
from ..sim.episode import Episode
from ..sim.people_detector import detect
from ..sim.range_sensor import scan, scan_due, yaw_rotation
from ..sim.state import Outcome, from_specs
from ..stages import ModelKind, stage_of_type
from ..world.spec import EnvSpec
from .core import Command, ControllerCore, CoreParams
from .node_params import HOVER_WITHIN, Resolved
from .sensed import SensedInputs, SensedParams

__all__ = [
    "ControllerLoop",
    "SimLoop",
    "controller_core",
    "controller_rows",
    "node_models",
    "sim_rows",
]


def node_models(
    models: Path,
    env: EnvSpec,
    fmt: str,
    policy: str | None = None,
    predictor: str | None = None,
    collision: str | None = None,
) -> ModelSet:
    """The model set a controller node flies in ``env``: among several policies the one of
    the environment type's stage (a hint: a folder of one stage's policies, or a policy named,
    flies any environment), each model checked.

    Raises:
        ValueError: a bad model folder or file (one line naming the file and the reason).
    """
    if Path(models).is_dir():
        stage = stage_of_type(env.env_type)
        chosen = find_model(Path(models), ModelKind.POLICY, policy, stage, fmt)
        policy = policy if chosen is None else chosen.name
    return ModelSet.load(models, policy, predictor, collision, fmt=fmt)


def controller_core(models: Path, env: EnvSpec, p: Resolved) -> tuple[ControllerCore, ModelSet]:
    """The core a controller node runs and the models it loaded.

    Raises:
        ValueError: a bad model folder or file (one line naming the file and the reason).
    """
    names = {k: p[k] or None for k in ("policy", "predictor", "collision")}
    files = node_models(models, env, p["format"], **names)
    params = CoreParams(max_age=p["max_age"], rate=p["rate"], frame=p["frame_id"],
                        area=p["area"], safety=p["safety"])  # fmt: skip
    sensed = None
    use_scan, use_people = p["obstacles"] != "map", p["people"] == "detections"
    if use_scan or use_people:
        checks = SensedParams(scan_max_age=p["scan_max_age"], people_max_age=p["people_max_age"],
                              body_frame=p["body_frame"])  # fmt: skip
        sensed = SensedInputs(scan=use_scan, people=use_people, params=checks)
    return ControllerCore(env, files, params, sensed=sensed), files


class ControllerLoop:
    """The controller node's decisions around a core, whatever transport carries them.

    Each method returns the command to publish now (None: nothing to publish); the node then
    publishes :meth:`reports` on its status topic and in its log.

    Args:
        core: the controller core.
        p: the node's parameters (``mode``, ``sync``, ``marker_rate``, ``watchdog_rate``).
        clock: s, monotonic (the markers' rate limit).
    """

    def __init__(self, core: ControllerCore, p: Resolved, clock=time.monotonic) -> None:
        self.core = core
        self.mode = p["mode"]
        self.sync = bool(p["sync"])
        self.frame = core.params.frame or "world"
        self.marker_period = 1.0 / p["marker_rate"]
        self.watchdog_period = 1.0 / p["watchdog_rate"]
        self.clock = clock
        self.commanded = -math.inf  # the stamp of the last drone odometry answered (sync)
        self.last_markers = -math.inf

    @property
    def hover_within(self) -> float:
        """s, the longest lost input takes to give hover: ``max_age`` + one watchdog period."""
        return self.core.params.max_age + self.watchdog_period

    def warnings(self) -> list[str]:
        """What the node should warn about at start (lost input hovering too late)."""
        if self.hover_within <= HOVER_WITHIN:
            return []
        return [f"lost input hovers only after up to {self.hover_within:.3f} s (max_age + "
                f"1 / watchdog_rate; aim for <= {HOVER_WITHIN:g} s)"]  # fmt: skip

    def drone(self, stamp, position, velocity, orientation, frame) -> Command | None:
        """The drone's odometry (world position and velocity, quaternion, its frame)."""
        self.core.observe_drone(stamp, position, velocity, orientation, frame)
        return self._answer()

    def person(self, index: int, stamp, position, velocity, frame) -> Command | None:
        """Person ``index``'s odometry (0 companion, 1.. bots)."""
        refused = self.core.observe_person(index, stamp, position, velocity, frame)
        return self._answer() if self.sync or refused is not None else None

    def points(self, stamp, points, frame) -> Command | None:
        """A range scan's returns (R, 3) m, body frame (None: a message that could not be
        read); the hover to publish at once when refused."""
        refused = self.core.observe_scan(stamp, points, frame)
        return self._answer() if refused is not None else None

    def detections(self, stamp, positions, frame) -> Command | None:
        """People detected at ground ``positions`` (N, 2) m (None: a message that could not be
        read); the hover to publish at once when refused."""
        refused = self.core.observe_people(stamp, positions, frame)
        return self._answer() if refused is not None else None

    def pause(self, paused: bool) -> Command | None:
        """Pause (the hover to publish now) or resume."""
        return self.core.pause(bool(paused))

    def watchdog(self) -> Command | None:
        """The timer's tick: hover when an input has not arrived for ``max_age`` s."""
        return self.core.watchdog()

    def _answer(self) -> Command | None:
        """Answer the newest drone odometry (sync: once every input carries its stamp; a
        refused message at once, with the hover)."""
        stamps = self.core.stamps
        drone = stamps[0]
        if (
            self.sync
            and not self.core.refused
            and not (np.all(stamps >= drone - 1e-9) and drone > self.commanded)
        ):
            return None
        self.commanded = drone
        return self.core.command()

    def markers_due(self, cmd: Command) -> bool:
        """Publish the live markers with ``cmd`` (not for a hover; at most ``marker_rate``)."""
        now = self.clock()
        if cmd.hover or now - self.last_markers < self.marker_period:
            return False
        self.last_markers = now
        return True

    def reports(self) -> list[str]:
        """The core's new status lines (once per cause, rate-limited)."""
        return self.core.pop_reports()


def _model_name(model: Any) -> str | None:
    if model is None:
        return None
    return str(getattr(model, "path", None) or model.stem)


def controller_rows(loop: ControllerLoop, files: ModelSet, p: Resolved) -> list[tuple[str, str]]:
    """What a controller node runs, for its start-up block."""
    core = loop.core
    if loop.sync:
        timing = "lockstep (sync): a frame is answered once every input carries its stamp"
    else:
        timing = "real time: each drone odometry is answered at once"
    if loop.mode == "velocity":
        command = (
            f"velocity: geometry_msgs/Twist on {p.shown('cmd_vel')}, body frame (yaw of the drone)"
        )
    else:
        command = (f"acceleration: geometry_msgs/AccelStamped on {p.shown('cmd_accel')}, frame "
                   f"'{loop.frame}', stamped as the odometry it answers")  # fmt: skip
    people = [p.shown("companion_odom")] + [p.shown("bot_odom", i=i) for i in range(1, core.people)]
    area = "none (no bounds)" if core.bounds is None else (
        f"{core.bounds[0].tolist()} .. {core.bounds[1].tolist()} m (brake at the bounds, "
        "fly back in from outside)")  # fmt: skip
    rows = [
        ("timing", timing),
        ("policy", _model_name(files.policy) or "?"),
        ("predictor", _model_name(files.predictor) or "constant velocity"),
        ("detector", _model_name(files.detector) or "off (no collision override)"),
        ("inputs", f"{p.shown('drone_odom')} (drone), {', '.join(people)} (people)"),
        ("command", command),
        ("rates", f"control {p['rate']:g} Hz, watchdog {p['watchdog_rate']:g} Hz (lost input "
                  f"hovers within {loop.hover_within:.3f} s), markers <= {p['marker_rate']:g} Hz"),
        ("frames", f"inputs in '{loop.frame}' (REP 103: x, y ground, z up); odometry twist in "
                   "its child frame (REP 105); body x forward, y left, z up"),
        ("area", area + ("; safety filter on" if p["safety"] else "; safety filter off")),
        ("status", f"{p.shown('status')} (why it hovers), pause on {p.shown('pause')}"),
    ]  # fmt: skip
    if core.sensed is not None:
        said = []
        if "scan" in core.sensed.names:
            kind = "PointCloud2" if p["obstacles"] == "points" else "LaserScan"
            said.append(
                f"obstacles from {kind} on {p.shown(p['obstacles'])} (frame "
                f"'{p['body_frame']}', stale after {p['scan_max_age']:g} s), not the map"
            )
        if "people" in core.sensed.names:
            said.append(f"bots from PoseArray on {p.shown('detections')} (tracked; stale after "
                        f"{p['people_max_age']:g} s)")  # fmt: skip
        rows.insert(5, ("sensed", "; ".join(said)))
    return rows


class SimLoop:
    """The simulator node's episode (see :mod:`nasfm.deploy.ros_sim`), transport-free.

    The node calls :meth:`offer_twist` / :meth:`offer_accel` from its subscriptions (any
    thread) and :meth:`run` with a function that publishes one frame's odometry.

    Args:
        env: the environment.
        conditions: what the drone flies under (flight model, sensing, wind, latency).
        p: the node's parameters (:data:`~nasfm.deploy.node_params.SIM_PARAMS`).
    """

    def __init__(self, env: EnvSpec, conditions: Conditions, p: Resolved,
                 params: SimParams = SimParams()) -> None:  # fmt: skip
        self.env, self.conditions, self.params = env, conditions, params
        self.flight = conditions.flight_model()
        self.world = from_specs([env], params=params, flight=self.flight)
        # load the kernels now, not in frame 0 (with throwaway disturbances: the episode's
        # wind and sensor noise start at its first frame)
        warm = Disturbances(conditions, self.world).air(self.world)
        step(self.world, np.zeros((1, 3)), params, self.flight, warm)
        self.senses = Disturbances(conditions, self.world)
        self.lockstep = bool(p["lockstep"])
        self.timeout = float(p["command_timeout"])
        self.rate = float(p["rate"])
        self.max_steps = int(p["max_steps"]) or int(self.world.max_steps[0])
        self.people = int(self.world.people_pos.shape[1])
        self.cond = threading.Condition()
        # a command: ("accel", m/s² world) or ("velocity", m/s setpoint), turned into the
        # step's acceleration when it is flown (a velocity setpoint holds until the next)
        self.pending: tuple[str, np.ndarray] | None = None
        self.latest: tuple[str, np.ndarray] = ("accel", np.zeros(3))
        self.frame_stamp = -1.0
        self.published = False
        self.missed = 0

    # --- commands (from the node's subscriptions)
    def _offer(self, command: tuple[str, np.ndarray]) -> None:
        with self.cond:
            self.latest = command
            if self.published and self.pending is None:
                self.pending = command
                self.cond.notify_all()

    def offer_twist(self, velocity: np.ndarray) -> None:
        """A velocity setpoint (m/s; body frame = world: the simulated drone keeps yaw 0)."""
        self._offer(("velocity", np.asarray(velocity, dtype=np.float64)))

    def offer_accel(self, stamp: float, accel: np.ndarray) -> None:
        """An acceleration (m/s², world) answering the frame stamped ``stamp`` s."""
        if self.lockstep and abs(stamp - self.frame_stamp) > 1e-6:
            return  # answers another frame
        self._offer(("accel", np.asarray(accel, dtype=np.float64)))

    def _accel_of(self, command: tuple[str, np.ndarray]) -> np.ndarray:
        """The step's acceleration, m/s²: a velocity setpoint ``v_sp`` gives ``(v_sp - v) / dt``
        at the drone's velocity now (so a hover setpoint keeps braking the drone to rest)."""
        kind, value = command
        if kind == "velocity":
            return (value - self.world.drone_vel[0]) / self.params.dt
        return value

    # --- the loop
    def odometry(self) -> list[tuple[np.ndarray, np.ndarray, str]]:
        """This frame's odometry as measured: ``(position, velocity, child frame)`` of each
        person (z = 0), then of the drone."""
        w = self.senses.seen(self.world)
        out = [(np.array([*w.people_pos[0, i], 0.0]), np.array([*w.people_vel[0, i], 0.0]),
                f"person{i}") for i in range(self.people)]  # fmt: skip
        out.append((w.drone_pos[0].copy(), w.drone_vel[0].copy(), "drone"))
        return out

    def sensed(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """This frame's range returns ((R, 3) m, body frame = world axes: yaw 0) and people
        detected ((N, 2) m, where the drone's estimate places them), each None when its
        sensor is not due (the sensors' rates: ``conditions.sensing``)."""
        s, w = self.conditions.sensing, self.world
        rot = yaw_rotation(np.zeros(1))
        points = detected = None
        if scan_due(s.range_sensor, w.step, w.dt)[0]:
            got = scan(s.range_sensor, w.solids, w.drone_pos, rot, w.noise_key, w.step)
            points = got.body_points()[0]
        if scan_due(s.detector, w.step, w.dt)[0]:
            seen = self.senses.seen(w)
            frame = detect(s.detector, w.solids, w.drone_pos, rot, w.people_pos, w.people_mask,
                           w.noise_key, w.step, reference=seen.drone_pos)  # fmt: skip
            detected = frame.pos[0][frame.valid[0]]
        return points, detected

    def _exchange(self, publish: Callable[[float], None], stamp: float, deadline: float,
                  stop: Callable[[], bool]) -> tuple[str, np.ndarray]:  # fmt: skip
        with self.cond:
            self.frame_stamp, self.pending, self.published = stamp, None, True
        publish(stamp)
        if self.lockstep:
            with self.cond:
                self.cond.wait_for(lambda: self.pending is not None or stop(),
                                   timeout=max(deadline - time.monotonic(), 0.0))  # fmt: skip
                command, self.published = self.pending, False
            if command is None:
                self.missed += 1
                command = ("accel", np.zeros(3))
            return command
        with self.cond:
            self.published = False
        time.sleep(max(deadline - time.monotonic(), 0.0))
        return self.latest

    def run(self, publish: Callable[[float], None], t0: float, controller_name: str,
            stop: Callable[[], bool] = lambda: False) -> Episode:  # fmt: skip
        """Fly the episode to its end (or ``max_steps``, or ``stop()``): ``publish(stamp)``
        publishes :meth:`odometry` stamped ``stamp`` s (frame ``t`` at ``t0 + t dt``)."""
        limit = self.max_steps
        T, P = limit + 1, self.people
        dpos, dvel, dacc = np.zeros((T, 3)), np.zeros((T, 3)), np.zeros((T, 3))
        ppos, pvel = np.zeros((T, P, 2)), np.zeros((T, P, 2))
        contact = np.zeros(T, dtype=np.int8)
        period = 1.0 / self.rate
        t = 0
        while True:
            w = self.world
            dpos[t], dvel[t] = w.drone_pos[0], w.drone_vel[0]
            ppos[t], pvel[t] = w.people_pos[0], w.people_vel[0]
            contact[t] = w.contact[0]
            if w.done[0] or t >= limit or stop():
                break
            wait = self.timeout if self.lockstep else period
            command = self._exchange(publish, t0 + t * self.params.dt, time.monotonic() + wait,
                                     stop)  # fmt: skip
            accel = self._accel_of(command)
            accel = np.where(np.isfinite(accel), accel, 0.0)
            delayed = self.senses.command(accel[None, :])
            with self.cond:
                self.world = step(w, delayed, self.params, self.flight, self.senses.air(w))
            dacc[t] = self.world.drone_acc[0]
            t += 1
        outcome = Outcome(int(self.world.outcome[0])) if self.world.done[0] else Outcome.TIMEOUT
        n = t + 1
        return Episode(self.env, controller_name, outcome, dpos[:n], dvel[:n], dacc[:n],
                       ppos[:n], pvel[:n], contact[:n], dt=self.world.dt)  # fmt: skip

    def summary(self, episode: Episode, out: Path | None) -> dict[str, Any]:
        """The episode's summary (``nasfm simulate``'s) with the commands missed in lockstep,
        the conditions when not ideal and the file written."""
        summary = episode_summary(episode)
        summary["missed_commands"] = self.missed
        if not self.conditions.is_ideal:
            summary["conditions"] = self.conditions.label
        if out is not None:
            summary["episode_file"] = str(out)
        return summary


def sim_rows(loop: SimLoop, p: Resolved, env_file: Path, flown: str) -> list[tuple[str, str]]:
    """What a simulator node runs, for its start-up block."""
    if loop.lockstep:
        timing = (f"lockstep: each frame waits up to {loop.timeout:g} s for the command that "
                  "answers it (then zero acceleration)")  # fmt: skip
    else:
        timing = f"real time at {loop.rate:g} Hz, with the latest command"
    people = [p.shown("companion_odom")] + [p.shown("bot_odom", i=i) for i in range(1, loop.people)]
    return [
        ("timing", timing),
        ("environment", f"{env_file} ({loop.env.env_type}, {loop.people} people, "
                        f"{loop.max_steps} frames at most)"),
        ("flown", flown or loop.conditions.label),
        ("publishes", f"{p.shown('drone_odom')}, {', '.join(people)} (nav_msgs/Odometry)"),
        ("commands", f"{p.shown('cmd_vel')} (Twist, body = world: yaw 0), {p.shown('cmd_accel')} "
                     "(AccelStamped, world)"),
        ("rates", f"frames every {loop.params.dt:g} s of simulated time"),
        ("frames", f"'{p['frame_id']}' (REP 103: x, y ground, z up); children person<i>, drone"),
    ]  # fmt: skip
