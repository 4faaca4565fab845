"""This project's simulator as a ROS 1 node (software in the loop): ``nasfm ros sim ENV.yaml``.

Publishes ``nav_msgs/Odometry`` of the drone, the companion and every bot (world frame, z up;
the people first, then the drone, all with the frame's stamp), applies the commands it receives
(``geometry_msgs/Twist`` velocity setpoints in the body frame, turned into the acceleration
``(R v_sp - v) / dt``, or ``geometry_msgs/AccelStamped`` in the world frame), steps
:func:`nasfm.sim.engine.step`, records the episode in the usual Parquet format
(:mod:`nasfm.episodes.store`) and prints its summary as one JSON line when the episode ends.

Under realistic :class:`~nasfm.sim.conditions.Conditions` (``nasfm ros sim ENV.yaml --flight
quadrotor+mocap``, or the file's ``flight:`` block) the drone is the named flight model in the
named wind, the odometry published is what the sensing model measures (the episode records
the truth), and each command reaches the drone ``latency`` control steps late.

``~lockstep: true`` (default): after publishing frame ``t`` the node waits for the command that
answers it (an AccelStamped with the frame's stamp, or the first Twist after publishing) for at
most ``~command_timeout`` s (then zero acceleration), so an episode over ROS is the same as
``nasfm simulate`` with the same controller, whatever the machine's load. ``~lockstep: false``:
the node runs in real time at ``~rate`` Hz with the latest command.

Parameters: ``drone_odom``, ``companion_odom``, ``bot_odom``, ``cmd_vel``, ``cmd_accel``,
``frame_id`` (as the controller node), ``rate`` (30), ``lockstep`` (true),
``command_timeout`` (1.0 s), ``max_steps`` (0: the environment's time limit),
``start_timeout`` (s to wait for a controller to connect, 60), ``start_delay`` (0.5 s
more), ``controller_name`` (``ros``).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from ..config import CONTROL_RATE, SimParams
from ..episodes.store import episode_summary, save_episode
from ..sim.conditions import IDEAL, Conditions, Disturbances, env_conditions
from ..sim.engine import step
from ..sim.episode import Episode
from ..sim.state import Outcome, from_specs
from ..world.spec import EnvSpec, load_env
from . import ros
from .ros import rospy

__all__ = ["SimNode", "main"]


class SimNode:
    """Steps one environment on the commands it receives (see the module docstring)."""

    def __init__(
        self, env: EnvSpec, params: SimParams = SimParams(), conditions: Conditions = IDEAL
    ) -> None:
        self.env = env
        self.params = params
        self.conditions = conditions
        self.flight = conditions.flight_model()
        self.world = from_specs([env], params=params, flight=self.flight)
        # load the kernels now, not in frame 0 (with throwaway disturbances: the episode's
        # wind and sensor noise start at its first frame)
        warm = Disturbances(conditions, self.world).air(self.world)
        step(self.world, np.zeros((1, 3)), params, self.flight, warm)
        self.senses = Disturbances(conditions, self.world)
        self.frame = ros.param("frame_id", "world")
        self.lockstep = bool(ros.param("lockstep", True))
        self.timeout = float(ros.param("command_timeout", 1.0))
        self.rate = float(ros.param("rate", CONTROL_RATE))
        self.max_steps = int(ros.param("max_steps", 0)) or int(self.world.max_steps[0])
        self.cond = threading.Condition()
        # a command: ("accel", m/s² world) or ("velocity", m/s setpoint), turned into the
        # step's acceleration when it is flown (a velocity setpoint holds until the next)
        self.pending: tuple[str, np.ndarray] | None = None
        self.latest: tuple[str, np.ndarray] = ("accel", np.zeros(3))
        self.frame_stamp = -1.0
        self.published = False
        self.missed = 0
        P = self.world.people_pos.shape[1]
        topics = [ros.param("companion_odom", "/companion/odom")]
        template = ros.param("bot_odom", "/bot{i}/odom")
        topics += [template.format(i=i) for i in range(1, P)]
        self.people_pubs = [rospy.Publisher(t, ros.Odometry, queue_size=10, tcp_nodelay=True)
                            for t in topics]  # fmt: skip
        self.drone_pub = rospy.Publisher(ros.param("drone_odom", "/drone/odom"), ros.Odometry,
                                         queue_size=10, tcp_nodelay=True)  # fmt: skip
        self.subs = [
            rospy.Subscriber(ros.param("cmd_vel", "/cmd_vel"), ros.Twist, self._twist,
                             queue_size=10, tcp_nodelay=True),
            rospy.Subscriber(ros.param("cmd_accel", "/cmd_accel"), ros.AccelStamped,
                             self._accel, queue_size=10, tcp_nodelay=True),
        ]  # fmt: skip

    # --- commands
    def _offer(self, command: tuple[str, np.ndarray]) -> None:
        with self.cond:
            self.latest = command
            if self.published and self.pending is None:
                self.pending = command
                self.cond.notify_all()

    def _twist(self, msg) -> None:
        v_sp = np.array([msg.linear.x, msg.linear.y, msg.linear.z])  # body = world (yaw 0)
        self._offer(("velocity", v_sp))

    def _accel_of(self, command: tuple[str, np.ndarray]) -> np.ndarray:
        """The step's acceleration, m/s²: a velocity setpoint ``v_sp`` gives ``(v_sp - v) / dt``
        at the drone's velocity now (so a hover setpoint keeps braking the drone to rest)."""
        kind, value = command
        if kind == "velocity":
            return (value - self.world.drone_vel[0]) / self.params.dt
        return value

    def _accel(self, msg) -> None:
        if self.lockstep and abs(ros.stamp_of(msg) - self.frame_stamp) > 1e-6:
            return  # answers another frame
        a = msg.accel.linear
        self._offer(("accel", np.array([a.x, a.y, a.z])))

    def wait_for_controller(self, timeout: float) -> bool:
        """Wait until every odometry topic has a subscriber and a command topic a publisher."""
        end = time.monotonic() + timeout
        while not rospy.is_shutdown() and time.monotonic() < end:
            pubs = [self.drone_pub, *self.people_pubs]
            if all(p.get_num_connections() > 0 for p in pubs) and any(
                s.get_num_connections() > 0 for s in self.subs
            ):
                return True
            time.sleep(0.05)
        rospy.logwarn("nasfm sim: no controller connected after %.1f s", timeout)
        return False

    # --- the loop
    def _publish(self, stamp: float) -> None:
        w = self.senses.seen(self.world)  # the odometry as measured (the truth if exact)
        for i, pub in enumerate(self.people_pubs):
            pos = (*w.people_pos[0, i], 0.0)
            vel = (*w.people_vel[0, i], 0.0)
            pub.publish(ros.odometry_msg(stamp, pos, vel, self.frame, f"person{i}"))
        self.drone_pub.publish(ros.odometry_msg(stamp, w.drone_pos[0], w.drone_vel[0],
                                                self.frame, "drone"))  # fmt: skip

    def _command(self, stamp: float, deadline: float) -> tuple[str, np.ndarray]:
        with self.cond:
            self.frame_stamp = stamp
            self.pending = None
            self.published = True
        self._publish(stamp)
        with self.cond:
            if self.lockstep:
                self.cond.wait_for(lambda: self.pending is not None or rospy.is_shutdown(),
                                   timeout=max(deadline - time.monotonic(), 0.0))  # fmt: skip
                command, self.published = self.pending, False
                if command is None:
                    self.missed += 1
                    command = ("accel", np.zeros(3))
                return command
            self.published = False
        rospy.sleep(max(deadline - time.monotonic(), 0.0))
        return self.latest

    def run(self, controller_name: str) -> Episode:
        """Fly the episode to its end (or ``max_steps``); returns the recording."""
        limit = self.max_steps
        T = limit + 1
        dpos, dvel, dacc = np.zeros((T, 3)), np.zeros((T, 3)), np.zeros((T, 3))
        P = self.world.people_pos.shape[1]
        ppos, pvel = np.zeros((T, P, 2)), np.zeros((T, P, 2))
        contact = np.zeros(T, dtype=np.int8)
        t0 = rospy.get_time()
        period = 1.0 / self.rate
        t = 0
        while True:
            w = self.world
            dpos[t], dvel[t] = w.drone_pos[0], w.drone_vel[0]
            ppos[t], pvel[t] = w.people_pos[0], w.people_vel[0]
            contact[t] = w.contact[0]
            if w.done[0] or t >= limit or rospy.is_shutdown():
                break
            wait = self.timeout if self.lockstep else period
            accel = self._accel_of(self._command(t0 + t * self.params.dt, time.monotonic() + wait))
            accel = np.where(np.isfinite(accel), accel, 0.0)
            command = self.senses.command(accel[None, :])
            with self.cond:
                self.world = step(w, command, self.params, self.flight, self.senses.air(w))
            dacc[t] = self.world.drone_acc[0]
            t += 1
        outcome = Outcome(int(self.world.outcome[0])) if self.world.done[0] else Outcome.TIMEOUT
        n = t + 1
        return Episode(self.env, controller_name, outcome, dpos[:n], dvel[:n], dacc[:n],
                       ppos[:n], pvel[:n], contact[:n], dt=self.world.dt)  # fmt: skip


def main(env_file: Path, out: Path | None, args: list[str], conditions: Conditions = IDEAL) -> None:
    """Start the node, fly the episode, save it (``out``) and print its summary (JSON).

    ``conditions``: the command line's (realistic ones win over the file's ``flight:`` block).
    """
    env = load_env(env_file)
    conditions = env_conditions(env, conditions)
    rospy.init_node("nasfm_sim", argv=["nasfm", *args], disable_signals=False)
    node = SimNode(env, conditions=conditions)
    node.wait_for_controller(float(ros.param("start_timeout", 60.0)))
    rospy.sleep(float(ros.param("start_delay", 0.5)))  # let the last connections settle
    episode = node.run(str(ros.param("controller_name", "ros")))
    if out is not None:
        save_episode(episode, out)
    summary = episode_summary(episode)
    summary["missed_commands"] = node.missed
    if not conditions.is_ideal:
        summary["conditions"] = conditions.label
    if out is not None:
        summary["episode_file"] = str(out)
    print(json.dumps(summary), flush=True)
    rospy.signal_shutdown("episode done")
