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

Private parameters (``_name:=value`` on the command line, or the parameter server; the topics
are parameters too): the table :data:`~nasfm.deploy.node_params.CONTROLLER_PARAMS`, which
``nasfm ros controller --help`` prints with each default and range. A value of the wrong type
or out of range stops the node at start with one line. At start the node logs one block:
its timing (``sync``: lockstep), policy, predictor, detector, topics, rates, frames, area, and
the parameters that came from the parameter server rather than the defaults (a parameter left
there by an earlier run shows here).

Failsafes: a refused or stale input, a lost odometry (no message for ``max_age`` s of the wall
clock: the hover is published within ``max_age`` + one watchdog period, 0.09 s by default),
a model output that is not finite, and pause all publish the hover command (zero velocity or
zero acceleration), again at every odometry message and watchdog tick while they last;
outside the area's bounds the command flies the drone back in. Each cause is said once (and
again at most every ``CoreParams.report_period`` s) as one line on ``~status`` and in the log.
"""

from __future__ import annotations

import threading
from pathlib import Path

from ..world.spec import load_env
from . import ros
from .core import Command
from .node_logic import ControllerLoop, controller_core, controller_rows
from .node_params import CONTROLLER_PARAMS, Resolved, startup_lines
from .ros import rospy

__all__ = ["ControllerNode", "main"]


class ControllerNode:
    """The node's ROS 1 wiring around a :class:`~nasfm.deploy.node_logic.ControllerLoop`."""

    def __init__(self, loop: ControllerLoop, p: Resolved) -> None:
        self.loop = loop
        self.lock = threading.Lock()
        core = loop.core
        if loop.mode == "velocity":
            self.pub = rospy.Publisher(p["cmd_vel"], ros.Twist, queue_size=1)
        else:
            self.pub = rospy.Publisher(p["cmd_accel"], ros.AccelStamped, queue_size=1)
        self.status = rospy.Publisher(p["status"], ros.String, queue_size=10, latch=True)
        self.markers = rospy.Publisher(p["markers"], ros.MarkerArray, queue_size=1)
        self.static = rospy.Publisher(p["markers"] + "/static", ros.MarkerArray, queue_size=1,
                                      latch=True)  # fmt: skip
        self.static.publish(ros.env_markers(core.env, loop.frame))
        self.subs = [
            rospy.Subscriber(p["drone_odom"], ros.Odometry, self._drone, queue_size=1,
                             tcp_nodelay=True),
            rospy.Subscriber(p["pause"], ros.Bool, self._pause),
        ]  # fmt: skip
        topics = [p.topic("companion_odom")]
        topics += [p.topic("bot_odom", i=i) for i in range(1, core.people)]
        for i, topic in enumerate(topics):
            self.subs.append(rospy.Subscriber(topic, ros.Odometry, self._person, callback_args=i,
                                              queue_size=1, tcp_nodelay=True))  # fmt: skip
        for line in loop.warnings():
            rospy.logwarn("nasfm controller: %s", line)
        self.timer = rospy.Timer(rospy.Duration(loop.watchdog_period), self._watchdog)

    # --- inputs
    def _drone(self, msg) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            self._publish(self.loop.drone(stamp, pos, vel, ros.orientation_of(msg),
                                          msg.header.frame_id))  # fmt: skip

    def _person(self, msg, index: int) -> None:
        stamp, pos, vel = ros.read_odometry(msg)
        with self.lock:
            self._publish(self.loop.person(index, stamp, pos, vel, msg.header.frame_id))

    def _pause(self, msg) -> None:
        with self.lock:
            self._publish(self.loop.pause(bool(msg.data)))
        rospy.loginfo("nasfm controller %s", "paused: hover" if msg.data else "resumed")

    def _watchdog(self, event) -> None:
        """Hover when an input has not arrived for ``max_age`` s of the wall clock."""
        with self.lock:
            self._publish(self.loop.watchdog())

    # --- outputs
    def _publish(self, cmd: Command | None) -> None:
        """Publish ``cmd`` (if any), its markers when due, and the core's new status lines."""
        if cmd is not None:
            if self.loop.mode == "velocity":
                self.pub.publish(ros.twist_msg(cmd.body_velocity))
            else:
                self.pub.publish(ros.accel_msg(cmd.stamp, cmd.accel, self.loop.frame))
            if self.loop.markers_due(cmd):
                drone = self.loop.core.drone_position
                self.markers.publish(ros.live_markers(self.loop.frame, drone, cmd.predicted,
                                                      cmd.accel))  # fmt: skip
        for line in self.loop.reports():
            self.status.publish(ros.String(data=line))
            (rospy.loginfo if line.startswith("ok") else rospy.logwarn)("nasfm: %s", line)


def main(models: Path, env_file: Path, args: list[str]) -> None:
    """Start the node (``args``: ROS remappings and ``_param:=value``) and spin.

    Raises:
        ValueError: a bad environment file, model folder, model file or parameter (one line,
            before the node publishes anything).
    """
    env = load_env(env_file)
    rospy.init_node("nasfm_controller", argv=["nasfm", *args], disable_signals=False)
    p = ros.params(CONTROLLER_PARAMS)
    for name, alone in (("obstacles", "map"), ("people", "odometry")):
        if p[name] != alone:  # (the ROS 1 node subscribes no scan nor detections)
            raise ValueError(f"parameter {name} of {rospy.get_name()}: {p[name]!r}: sensed "
                             f"inputs need the ROS 2 node (nasfm ros2 controller)")  # fmt: skip
    core, files = controller_core(models, env, p)
    loop = ControllerLoop(core, p)
    node = ControllerNode(loop, p)
    block = startup_lines("nasfm controller (ROS 1) runs:", controller_rows(loop, files, p), p,
                          "the parameter server")  # fmt: skip
    rospy.loginfo("\n".join(block))
    rospy.spin()
    node.timer.shutdown()
