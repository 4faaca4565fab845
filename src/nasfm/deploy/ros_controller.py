"""The controller as a ROS 1 node (the thesis's ``move_drone_node``): ``nasfm ros controller``.

Subscribes ``nav_msgs/Odometry`` of the drone, the companion and each bot of the environment
file; runs :class:`~nasfm.deploy.core.ControllerCore` (which checks every input and every
command: whatever it is sent, the node publishes nothing but finite commands within the
vehicle's limits, and hover when anything is wrong); publishes the command as a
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
``pause``              ``/nasfm/pause``    ``std_msgs/Bool``: true = hover until false
``status``             ``/nasfm/status``   ``std_msgs/String`` (latched): why it hovers
``frame_id``           ``world``           the frame every odometry must be in
``max_age``            ``0.08``            s, older input ⇒ hover (also on the wall clock)
``watchdog_rate``      ``100``             Hz, how often lost input is checked
``sync``               ``false``           command once all inputs share the drone's stamp
``format``             ``onnx``            model files: ``onnx`` or ``npz``
``policy`` ...         ``""``              model names (``predictor: cv``, ``collision: off``)
``area`` / ``safety``  ``true`` / ``false``  area brake / the braking safety filter
``rate``               ``30``              Hz, the control rate the velocity setpoint assumes
=====================  ==================  ==================================================

Failsafes: a refused or stale input, a lost odometry (no message for ``max_age`` s of the wall
clock: the hover is published within ``max_age`` + one watchdog period, 0.09 s by default),
a model output that is not finite, and pause all publish the hover command (zero velocity or
zero acceleration), again at every odometry message and watchdog tick while they last;
outside the area's bounds the command flies the drone back in. Each cause is said once (and
again at most every ``CoreParams.report_period`` s) as one line on ``~status`` and in the log.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ..config import CONTROL_RATE
from ..stages import stage_of_type
from ..world.spec import load_env
from . import ros
from .core import Command, ControllerCore, CoreParams
from .ros import rospy
from .runtime import load_models

__all__ = ["ControllerNode", "main"]

#: s, the longest the node may take to hover after its input stops (issue 31's target); the
#: node warns at start when ``max_age`` + the watchdog period exceed it.
HOVER_WITHIN = 0.1


class ControllerNode:
    """The node's wiring around a :class:`ControllerCore` (all ROS I/O is here)."""

    def __init__(self, core: ControllerCore) -> None:
        self.core = core
        self.lock = threading.Lock()
        self.mode = ros.param("mode", "velocity")
        if self.mode not in ("velocity", "acceleration"):
            raise ValueError(f"~mode: {self.mode!r}: velocity or acceleration")
        self.frame = core.params.frame or "world"
        self.sync = bool(ros.param("sync", False))
        self.commanded = -np.inf  # stamp of the last drone odometry answered (sync mode)
        self.last_markers = 0.0
        self.marker_period = 1.0 / float(ros.param("marker_rate", 10.0))
        if self.mode == "velocity":
            self.pub = rospy.Publisher(ros.param("cmd_vel", "/cmd_vel"), ros.Twist, queue_size=1)
        else:
            topic = ros.param("cmd_accel", "/cmd_accel")
            self.pub = rospy.Publisher(topic, ros.AccelStamped, queue_size=1)
        self.status = rospy.Publisher(ros.param("status", "/nasfm/status"), ros.String,
                                      queue_size=10, latch=True)  # fmt: skip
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
        period = 1.0 / float(ros.param("watchdog_rate", 100.0))
        if core.params.max_age + period > HOVER_WITHIN:
            rospy.logwarn("nasfm controller: lost input hovers only after up to %.3f s "
                          "(max_age + 1 / watchdog_rate; aim for <= %.2f s)",
                          core.params.max_age + period, HOVER_WITHIN)  # fmt: skip
        self.timer = rospy.Timer(rospy.Duration(period), self._watchdog)

    # --- inputs
    def _drone(self, msg) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            self.core.observe_drone(stamp, pos, vel, ros.orientation_of(msg),
                                    msg.header.frame_id)  # fmt: skip
            self._maybe_command()
            self._say()

    def _person(self, msg, index: int) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            refused = self.core.observe_person(index, stamp, pos, vel, msg.header.frame_id)
            if self.sync or refused is not None:
                self._maybe_command()
            self._say()

    def _pause(self, msg) -> None:
        with self.lock:
            cmd = self.core.pause(bool(msg.data))
            if cmd is not None:
                self._publish(cmd)
            self._say()
        rospy.loginfo("nasfm controller %s", "paused: hover" if msg.data else "resumed")

    # --- outputs
    def _maybe_command(self) -> None:
        """Answer the newest drone odometry (sync: once every input carries its stamp; a
        refused message at once, with the hover)."""
        stamps = self.core.stamps
        drone = stamps[0]
        if (
            self.sync
            and not self.core.refused
            and not (np.all(stamps >= drone - 1e-9) and drone > self.commanded)
        ):
            return
        self.commanded = drone
        self._publish(self.core.command())

    def _publish(self, cmd: Command) -> None:
        if self.mode == "velocity":
            self.pub.publish(ros.twist_msg(cmd.body_velocity))
        else:
            self.pub.publish(ros.accel_msg(cmd.stamp, cmd.accel, self.frame))
        now = time.monotonic()
        if not cmd.hover and now - self.last_markers >= self.marker_period:
            self.last_markers = now
            drone = self.core.drone_position
            markers = ros.live_markers(self.frame, drone, cmd.predicted, cmd.accel)
            self.markers.publish(markers)

    def _say(self) -> None:
        """The core's new status lines: on ``~status`` and in the log."""
        for line in self.core.pop_reports():
            self.status.publish(ros.String(data=line))
            (rospy.loginfo if line.startswith("ok") else rospy.logwarn)("nasfm: %s", line)

    def _watchdog(self, event) -> None:
        """Hover when an input has not arrived for ``max_age`` s of the wall clock."""
        with self.lock:
            cmd = self.core.watchdog()
            if cmd is not None:
                self._publish(cmd)
            self._say()


def _core_params() -> CoreParams:
    default = CoreParams()
    return CoreParams(
        max_age=float(ros.param("max_age", default.max_age)),
        rate=float(ros.param("rate", CONTROL_RATE)),
        frame=str(ros.param("frame_id", default.frame)),
        area=bool(ros.param("area", default.area)),
        safety=bool(ros.param("safety", default.safety)),
    )


def main(models: Path, env_file: Path, args: list[str]) -> None:
    """Start the node (``args``: ROS remappings and ``_param:=value``) and spin.

    Raises:
        ValueError: a bad environment file, model folder or model file (one line, before the
            node publishes anything).
    """
    env = load_env(env_file)
    rospy.init_node("nasfm_controller", argv=["nasfm", *args], disable_signals=False)
    names = {k: ros.param(k, "") or None for k in ("policy", "predictor", "collision")}
    fmt = str(ros.param("format", "onnx"))
    files = load_models(models, fmt, **names, stage=stage_of_type(env.env_type))
    node = ControllerNode(ControllerCore(env, files, _core_params()))
    rospy.loginfo("nasfm controller: %s, mode %s", Path(files.policy.path).name, node.mode)
    rospy.spin()
