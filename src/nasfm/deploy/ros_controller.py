"""The controller as a ROS 1 node (the thesis's ``move_drone_node``): ``nasfm ros controller``.

Subscribes ``nav_msgs/Odometry`` of the drone, the companion and each bot of the environment
file; runs :class:`~nasfm.deploy.core.ControllerCore`; publishes the command as a
``geometry_msgs/Twist`` velocity setpoint in the drone's body frame (``~mode: velocity``, the
AR.Drone interface: the acceleration integrated into a velocity) or a
``geometry_msgs/AccelStamped`` acceleration setpoint in the world frame (``~mode:
acceleration``, stamped with the odometry it answers); ``visualization_msgs/MarkerArray`` of
the obstacles (latched), the predicted companion position and the command.

Private parameters (``_name:=value`` on the command line, or the parameter server):

=====================  ==================  ==================================================
parameter              default             meaning
=====================  ==================  ==================================================
``drone_odom``         ``/drone/odom``     the drone's odometry
``companion_odom``     ``/companion/odom`` the companion's odometry
``bot_odom``           ``/bot{i}/odom``    bot ``i`` (1..), ``{i}`` is replaced
``mode``               ``velocity``        ``velocity`` (Twist) or ``acceleration``
``cmd_vel``            ``/cmd_vel``        Twist topic
``cmd_accel``          ``/cmd_accel``      AccelStamped topic
``markers``            ``/nasfm/markers``  MarkerArray topic
``pause``              ``/nasfm/pause``    ``std_msgs/Bool``: true = publish nothing
``frame_id``           ``world``           the world frame's name
``max_age``            ``0.25``            s, older input ⇒ hover (also on the wall clock)
``watchdog_rate``      ``50``              Hz, how often stale input is checked
``sync``               ``false``           command once all inputs share the drone's stamp
``format``             ``onnx``            model files: ``onnx`` or ``npz``
``policy`` ...         ``""``              model names (``predictor: cv``, ``collision: off``)
``area`` / ``safety``  ``true`` / ``false``  area brake / the braking safety filter
``rate``               ``30``              Hz, the control rate the velocity setpoint assumes
=====================  ==================  ==================================================
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ..stages import stage_of_type
from ..world.spec import load_env
from . import ros
from .core import Command, ControllerCore, CoreParams
from .ros import rospy
from .runtime import load_models

__all__ = ["ControllerNode", "main"]


class ControllerNode:
    """The node's wiring around a :class:`ControllerCore` (all ROS I/O is here)."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        self.lock = threading.Lock()
        self.paused = False
        self.frame = ros.param("frame_id", "world")
        self.mode = ros.param("mode", "velocity")
        if self.mode not in ("velocity", "acceleration"):
            raise ValueError(f"~mode: {self.mode!r}: velocity or acceleration")
        self.sync = bool(ros.param("sync", False))
        self.max_age = core.params.max_age
        self.yaw = 0.0
        self.received = np.full(1 + core.people, np.nan)  # monotonic receipt times
        self.stamps = np.full(1 + core.people, np.nan)
        self.commanded = -np.inf  # stamp of the last drone odometry answered (sync mode)
        self.last_markers = 0.0
        self.marker_period = 1.0 / float(ros.param("marker_rate", 10.0))
        if self.mode == "velocity":
            self.pub = rospy.Publisher(ros.param("cmd_vel", "/cmd_vel"), ros.Twist, queue_size=1)
        else:
            topic = ros.param("cmd_accel", "/cmd_accel")
            self.pub = rospy.Publisher(topic, ros.AccelStamped, queue_size=1)
        markers = ros.param("markers", "/nasfm/markers")
        self.markers = rospy.Publisher(markers, ros.MarkerArray, queue_size=1)
        self.static = rospy.Publisher(markers + "/static", ros.MarkerArray, queue_size=1,
                                      latch=True)  # fmt: skip
        self.static.publish(ros.env_markers(core.env, self.frame))
        self.subs = [
            rospy.Subscriber(ros.param("drone_odom", "/drone/odom"), ros.Odometry, self._drone,
                             queue_size=1, tcp_nodelay=True),
            rospy.Subscriber(ros.param("pause", "/nasfm/pause"), ros.Bool, self._pause),
        ]  # fmt: skip
        topics = [ros.param("companion_odom", "/companion/odom")]
        template = ros.param("bot_odom", "/bot{i}/odom")
        topics += [template.format(i=i) for i in range(1, core.people)]
        for i, topic in enumerate(topics):
            self.subs.append(rospy.Subscriber(topic, ros.Odometry, self._person, callback_args=i,
                                              queue_size=1, tcp_nodelay=True))  # fmt: skip
        period = 1.0 / float(ros.param("watchdog_rate", 50.0))
        self.timer = rospy.Timer(rospy.Duration(period), self._watchdog)

    # --- inputs
    def _drone(self, msg) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            self.yaw = ros.yaw_of(msg)
            self.core.observe_drone(stamp, pos, vel)
            self.received[0], self.stamps[0] = time.monotonic(), stamp
            self._maybe_command()

    def _person(self, msg, index: int) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            self.core.observe_person(index, stamp, pos, vel)
            self.received[1 + index], self.stamps[1 + index] = time.monotonic(), stamp
            if self.sync:
                self._maybe_command()

    def _pause(self, msg) -> None:
        with self.lock:
            self.paused = bool(msg.data)
        rospy.loginfo("nasfm controller %s", "paused" if msg.data else "resumed")

    # --- outputs
    def _maybe_command(self) -> None:
        """Answer the newest drone odometry (sync: once every input carries its stamp)."""
        drone_stamp = self.stamps[0]
        if self.sync and not (np.all(self.stamps >= drone_stamp - 1e-9)
                              and drone_stamp > self.commanded):  # fmt: skip
            return
        self.commanded = drone_stamp
        cmd = self.core.command(drone_stamp)
        if cmd is not None:
            self._publish(cmd)

    def _publish(self, cmd: Command) -> None:
        if self.paused:
            return
        if self.mode == "velocity":
            self.pub.publish(ros.body_twist(cmd.velocity, self.yaw))
        else:
            self.pub.publish(ros.accel_msg(cmd.stamp, cmd.accel, self.frame))
        now = time.monotonic()
        if not cmd.hover and now - self.last_markers >= self.marker_period:
            self.last_markers = now
            drone = self.core.drone_position
            markers = ros.live_markers(self.frame, drone, cmd.predicted, cmd.accel)
            self.markers.publish(markers)

    def _watchdog(self, event) -> None:
        """Hover when an input has not arrived for ``max_age`` s of wall-clock time."""
        with self.lock:
            if not self.core.ready:
                return
            age = time.monotonic() - self.received
            if np.nanmax(age) > self.max_age:
                cmd = self.core.hover(self.stamps[0], f"no input for {np.nanmax(age):.3f} s")
                self._publish(cmd)


def _core_params() -> CoreParams:
    return CoreParams(
        max_age=float(ros.param("max_age", 0.25)),
        rate=float(ros.param("rate", 30.0)),
        area=bool(ros.param("area", True)),
        safety=bool(ros.param("safety", False)),
    )


def main(models: Path, env_file: Path, args: list[str]) -> None:
    """Start the node (``args``: ROS remappings and ``_param:=value``) and spin."""
    env = load_env(env_file)
    rospy.init_node("nasfm_controller", argv=["nasfm", *args], disable_signals=False)
    names = {k: ros.param(k, "") or None for k in ("policy", "predictor", "collision")}
    fmt = str(ros.param("format", "onnx"))
    files = load_models(models, fmt, **names, stage=stage_of_type(env.env_type))
    node = ControllerNode(ControllerCore(env, files, _core_params()))
    rospy.loginfo("nasfm controller: %s, mode %s", Path(files.policy.path).name, node.mode)
    rospy.spin()
