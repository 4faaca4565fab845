"""Messages to and from arrays, for ROS 1 and ROS 2 alike (their message fields are the same).

Every function takes a :class:`Messages`: the message classes of one ROS version and its two
ways with time (``rospy.Time`` for ROS 1, ``builtin_interfaces/Time`` for ROS 2). The edges
(:mod:`.ros` for ROS 1, :mod:`.ros2` for ROS 2) build theirs; nothing here imports ROS.
Messages are built with keyword arguments, which both versions' classes take.

Frames and units (REP 103 / REP 105): world frame x, y on the ground, z up, metres; the body
frame of the drone x forward, y left, z up; an odometry's pose in its header's frame (the world),
its twist in the child frame (the body); ``geometry_msgs/Twist`` velocities in m/s and rad/s,
accelerations in m/s². People's odometry: their ground position (z = 0) and velocity.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..world.spec import EnvSpec
from .guard import yaw_of_quaternion

__all__ = [
    "Messages",
    "accel_msg",
    "env_markers",
    "live_markers",
    "odometry_msg",
    "orientation_of",
    "read_accel",
    "read_odometry",
    "read_twist",
    "twist_msg",
]


@dataclasses.dataclass(frozen=True)
class Messages:
    """One ROS version's message classes and time conversions.

    Attributes:
        time: s -> the header stamp type.
        seconds: a header stamp -> s.
    """

    Odometry: Any
    Twist: Any
    AccelStamped: Any
    Vector3: Any
    Point: Any
    ColorRGBA: Any
    Marker: Any
    MarkerArray: Any
    time: Callable[[float], Any]
    seconds: Callable[[Any], float]


def _vec(M: Messages, values) -> Any:
    x, y, z = (float(v) for v in values)
    return M.Vector3(x=x, y=y, z=z)


def _point(M: Messages, values) -> Any:
    x, y, z = (float(v) for v in values)
    return M.Point(x=x, y=y, z=z)


def odometry_msg(M: Messages, stamp: float, position, velocity, frame_id: str, child: str) -> Any:
    """An ``Odometry`` at ``stamp`` s: world-frame position (m) and velocity (m/s), yaw 0
    (the child frame aligned with the world, so the twist is in the world's axes too)."""
    msg = M.Odometry()
    msg.header.stamp = M.time(stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    msg.pose.pose.position = _point(M, position)
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear = _vec(M, velocity)
    return msg


def orientation_of(msg: Any) -> np.ndarray:
    """(4,) the orientation quaternion ``(x, y, z, w)`` of an odometry message."""
    q = msg.pose.pose.orientation
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def read_odometry(M: Messages, msg: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """(stamp s, world position (3,) m, world velocity (3,) m/s) of an odometry message.

    REP 105 gives the twist in the child (body) frame; it is rotated into the world by the yaw
    (roll and pitch of a multirotor at these speeds are ignored). A quaternion that is not
    finite gives a velocity that is not: the core refuses the message for either.
    """
    p = msg.pose.pose.position
    t = msg.twist.twist.linear
    yaw = yaw_of_quaternion(orientation_of(msg))
    c, s = math.cos(yaw), math.sin(yaw)
    vel = np.array([c * t.x - s * t.y, s * t.x + c * t.y, t.z])
    return M.seconds(msg.header.stamp), np.array([p.x, p.y, p.z]), vel


def twist_msg(M: Messages, body_velocity: np.ndarray) -> Any:
    """A ``Twist`` velocity setpoint in the body frame (x forward, y left, z up; yaw rate 0)."""
    msg = M.Twist()
    msg.linear = _vec(M, body_velocity)
    return msg


def read_twist(msg: Any) -> np.ndarray:
    """(3,) m/s, a ``Twist``'s linear velocity."""
    v = msg.linear
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def accel_msg(M: Messages, stamp: float, accel_world: np.ndarray, frame_id: str) -> Any:
    """An ``AccelStamped`` acceleration setpoint (world frame, m/s²), stamped like its input."""
    msg = M.AccelStamped()
    msg.header.stamp = M.time(stamp)
    msg.header.frame_id = frame_id
    msg.accel.linear = _vec(M, accel_world)
    return msg


def read_accel(M: Messages, msg: Any) -> tuple[float, np.ndarray]:
    """(stamp s, (3,) m/s²) of an ``AccelStamped``."""
    a = msg.accel.linear
    return M.seconds(msg.header.stamp), np.array([a.x, a.y, a.z], dtype=np.float64)


def _marker(M: Messages, mid: int, kind: int, frame_id: str, rgba, pos, scale, ns: str) -> Any:
    m = M.Marker()
    m.header.frame_id = frame_id
    m.ns, m.id, m.type, m.action = ns, int(mid), int(kind), int(M.Marker.ADD)
    m.pose.position = _point(M, pos)
    m.pose.orientation.w = 1.0
    m.scale = _vec(M, scale)
    r, g, b, a = (float(v) for v in rgba)
    m.color = M.ColorRGBA(r=r, g=g, b=b, a=a)
    return m


def env_markers(M: Messages, env: EnvSpec, frame_id: str) -> Any:
    """The static obstacles of an environment, for RViz / Foxglove."""
    grey, green = (0.6, 0.6, 0.6, 1.0), (0.2, 0.6, 0.2, 0.8)
    K = M.Marker
    out = []
    for w in env.walls:
        m = _marker(M, len(out), K.CUBE, frame_id, grey, w.center, w.size, "walls")
        m.pose.orientation.z, m.pose.orientation.w = math.sin(w.yaw / 2), math.cos(w.yaw / 2)
        out.append(m)
    for t in env.trunks:
        centre = (t.center[0], t.center[1], t.height / 2)
        scale = (2 * t.radius, 2 * t.radius, t.height)
        out.append(_marker(M, len(out), K.CYLINDER, frame_id, grey, centre, scale, "trunks"))
    for c in env.canopies:
        scale = (2 * c.radius,) * 3
        out.append(_marker(M, len(out), K.SPHERE, frame_id, green, c.center, scale, "canopies"))
    return M.MarkerArray(markers=out)


def live_markers(M: Messages, frame_id: str, drone, predicted, accel) -> Any:
    """The companion's predicted centre point (sphere) and the command (arrow from the drone)."""
    out = []
    if predicted is not None and np.isfinite(predicted).all():
        pos = (predicted[0], predicted[1], 1.2)
        blue = (0.1, 0.4, 1.0, 0.9)
        out.append(_marker(M, 0, M.Marker.SPHERE, frame_id, blue, pos, (0.2,) * 3, "predicted"))
    arrow = _marker(M, 1, M.Marker.ARROW, frame_id, (1.0, 0.3, 0.1, 1.0), (0, 0, 0),
                    (0.05, 0.1, 0.1), "command")  # fmt: skip
    start = np.asarray(drone, dtype=np.float64)
    end = start + 0.3 * np.asarray(accel, dtype=np.float64)
    arrow.points = [_point(M, start), _point(M, end)]
    out.append(arrow)
    return M.MarkerArray(markers=out)
