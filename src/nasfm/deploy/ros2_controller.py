"""The controller as a ROS 2 node: ``nasfm ros2 controller --models M --env E [--ros-args ...]``.

The contract of ROS 1's node (:mod:`.ros_controller`), the ROS 2 way. Subscribes
``nav_msgs/Odometry`` of the drone, the companion and each bot of the environment file; runs
:class:`~nasfm.deploy.core.ControllerCore` through :class:`~nasfm.deploy.node_logic.
ControllerLoop` (the same decisions as ROS 1's node: whatever it is sent, the node publishes
nothing but finite commands within the vehicle's limits, and hover when anything is wrong);
publishes the command as a ``geometry_msgs/Twist`` velocity setpoint in the drone's body frame
(``mode: velocity``) or a ``geometry_msgs/AccelStamped`` acceleration setpoint in the world
frame (``mode: acceleration``, stamped with the odometry it answers);
``visualization_msgs/MarkerArray`` of the obstacles (transient local), the predicted companion
position and the command; ``std_msgs/String`` status lines (transient local: why it hovers,
once per cause); ``std_msgs/Bool`` on the pause topic: true = hover until false.

Frames (REP 103 / REP 105): every odometry's header frame is the world frame (``frame_id``,
default ``world``: x, y on the ground, z up, metres), its pose in that frame, its twist in its
child (body) frame, rotated into the world by the yaw; the Twist command is in the body frame
of the drone (x forward, y left, z up), the AccelStamped in the world frame.

Parameters (declared with descriptors: description, range, choices; ``--ros-args -p
name:=value``): the table :data:`~nasfm.deploy.node_params.CONTROLLER_PARAMS` less its topics,
which ``nasfm ros2 controller --help`` prints with each default and range. Topics by their
default names, remapped the ROS 2 way (``--ros-args -r /drone/odom:=/mocap/drone``). QoS per
topic: :mod:`.ros2`. At start the node logs one block: timing (``sync``: lockstep), policy,
predictor, detector, topics, rates, frames, area, and the parameters given rather than
defaulted.

Failsafes (the core's): a refused or stale input, lost odometry (no message for ``max_age`` s of
the wall clock: hover within ``max_age`` + one watchdog period, 0.09 s by default), a model
output that is not finite, and pause all publish the hover command (zero velocity or zero
acceleration), again at every odometry message and watchdog tick while they last; outside the
area's bounds the command flies the drone back in.
"""

from __future__ import annotations

import threading
from pathlib import Path

from ..world.spec import EnvSpec, load_env
from . import ros2
from .core import Command
from .node_logic import ControllerLoop, controller_core, controller_rows
from .node_params import CONTROLLER_PARAMS, Resolved, show_value, startup_lines
from .rosmsg import (
    accel_msg,
    env_markers,
    live_markers,
    orientation_of,
    read_cloud,
    read_odometry,
    read_poses,
    read_scan,
    twist_msg,
)

__all__ = ["ControllerNode", "main", "start"]

_M = ros2.MSG


class ControllerNode:
    """The ROS 2 wiring of a :class:`~nasfm.deploy.node_logic.ControllerLoop` on ``node``."""

    def __init__(self, node: ros2.Node, loop: ControllerLoop, p: Resolved) -> None:
        self.node, self.loop = node, loop
        self.log = node.get_logger()
        self.lock = threading.Lock()
        core = loop.core
        if loop.mode == "velocity":
            self.pub = node.create_publisher(ros2.Twist, p["cmd_vel"], ros2.COMMAND)
        else:
            self.pub = node.create_publisher(ros2.AccelStamped, p["cmd_accel"], ros2.COMMAND)
        self.status = node.create_publisher(ros2.String, p["status"], ros2.LATCHED)
        self.markers = node.create_publisher(ros2.MarkerArray, p["markers"], ros2.COMMAND)
        self.static = node.create_publisher(ros2.MarkerArray, p["markers"] + "/static",
                                            ros2.LATCHED)  # fmt: skip
        self.static.publish(env_markers(_M, core.env, loop.frame))
        odom_qos = ros2.LOCKSTEP if loop.sync else ros2.SENSOR
        self.subs = [
            node.create_subscription(ros2.Odometry, p["drone_odom"], self._drone, odom_qos),
            node.create_subscription(ros2.Bool, p["pause"], self._pause, ros2.COMMAND),
        ]
        topics = [p.topic("companion_odom")]
        topics += [p.topic("bot_odom", i=i) for i in range(1, core.people)]
        for i, topic in enumerate(topics):
            self.subs.append(node.create_subscription(
                ros2.Odometry, topic, lambda msg, i=i: self._person(msg, i), odom_qos))  # fmt: skip
        if p["obstacles"] == "points":
            self.subs.append(
                node.create_subscription(
                    ros2.PointCloud2, p["points"], lambda m: self._sensed(m, read_cloud), odom_qos
                )
            )
        elif p["obstacles"] == "scan":
            self.subs.append(
                node.create_subscription(
                    ros2.LaserScan, p["scan"], lambda m: self._sensed(m, read_scan), odom_qos
                )
            )
        if p["people"] == "detections":
            self.subs.append(
                node.create_subscription(
                    ros2.PoseArray, p["detections"], lambda m: self._sensed(m, read_poses), odom_qos
                )
            )
        self.timer = node.create_timer(loop.watchdog_period, self._watchdog)  # fmt: skip

    # --- inputs
    def _drone(self, msg) -> None:
        stamp, pos, vel = read_odometry(_M, msg)
        with self.lock:
            self._publish(self.loop.drone(stamp, pos, vel, orientation_of(msg),
                                          msg.header.frame_id))  # fmt: skip

    def _person(self, msg, index: int) -> None:
        stamp, pos, vel = read_odometry(_M, msg)
        with self.lock:
            self._publish(self.loop.person(index, stamp, pos, vel, msg.header.frame_id))

    def _sensed(self, msg, read) -> None:
        """A scan, a point cloud or detected people: read (None: a malformed message, which
        the core refuses), then given to the loop."""
        try:
            values = read(msg)
        except ValueError:
            values = None
        stamp, frame = ros2.seconds(msg.header.stamp), msg.header.frame_id
        take = self.loop.detections if read is read_poses else self.loop.points
        with self.lock:
            self._publish(take(stamp, values, frame))

    def _pause(self, msg) -> None:
        with self.lock:
            self._publish(self.loop.pause(bool(msg.data)))
        self.log.info("paused: hover" if msg.data else "resumed")

    def _watchdog(self) -> None:
        with self.lock:
            self._publish(self.loop.watchdog())

    # --- outputs
    def _publish(self, cmd: Command | None) -> None:
        """Publish ``cmd`` (if any), its markers when due, and the core's new status lines."""
        if cmd is not None:
            if self.loop.mode == "velocity":
                self.pub.publish(twist_msg(_M, cmd.body_velocity))
            else:
                self.pub.publish(accel_msg(_M, cmd.stamp, cmd.accel, self.loop.frame))
            if self.loop.markers_due(cmd):
                drone = self.loop.core.drone_position
                self.markers.publish(live_markers(_M, self.loop.frame, drone, cmd.predicted,
                                                  cmd.accel))  # fmt: skip
        for line in self.loop.reports():
            self.status.publish(ros2.String(data=line))
            if line.startswith("ok"):  # (one severity per call site: rclpy's rule)
                self.log.info(line)
            else:
                self.log.warning(line)


def start(
    node: ros2.Node, models: Path, env: EnvSpec, defaults: dict[str, object] | None = None
) -> ControllerNode:
    """The controller on ``node``: its parameters declared and read (``defaults``: values
    that replace the table's defaults), its models loaded, its start-up block logged.

    Raises:
        ValueError: a bad model folder, model file or parameter (one line).
    """
    p = ros2.declare(node, CONTROLLER_PARAMS, defaults)
    core, files = controller_core(models, env, p)
    loop = ControllerLoop(core, p)
    wiring = ControllerNode(node, loop, p)
    rows = controller_rows(loop, files, p)
    if defaults:
        shown = ", ".join(f"{k}={show_value(v)}" for k, v in defaults.items() if k not in p.given)
        rows.append(("defaults", f"{shown} (beside the simulator in lockstep)"))
    else:
        for line in loop.warnings():
            node.get_logger().warning(line)
    block = startup_lines("nasfm controller (ROS 2) runs:", rows, p, "--ros-args")
    node.get_logger().info("\n".join(block))
    return wiring


def main(models: Path, env_file: Path, args: list[str]) -> None:
    """Start the node (``args``: ``--ros-args ...``) and spin until shut down.

    Raises:
        ValueError: a bad environment file, model folder, model file, parameter or argument
            (one line, before the node publishes anything).
    """
    env = load_env(env_file)
    with ros2.session(args):
        node = ros2.Node("nasfm_controller")
        try:
            start(node, models, env)
            ros2.rclpy.spin(node)
        finally:
            node.destroy_node()
