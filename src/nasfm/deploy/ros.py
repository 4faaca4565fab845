"""The ROS 1 edge: rospy, the message types, and conversions to and from arrays.

ROS 1 comes from Debian's packages (``ros-core python3-rospy python3-nav-msgs
python3-geometry-msgs python3-visualization-msgs``), installed into the system Python's
``/usr/lib/python3/dist-packages``. The project's virtual environment does not see that folder,
so this module **appends** it to ``sys.path`` (after every entry of the environment, so the
environment's numpy and yaml win) before ``import rospy``. Only the ROS modules
(:mod:`.ros_controller`, :mod:`.ros_sim`, :mod:`nasfm.bench.ros`) import this one; the base
package never needs ROS. Set ``NASFM_ROS_PYTHONPATH`` to use another folder.

Frames and units (REP 103): world frame x, y on the ground, z up, metres; body frame of the drone
x forward, y left, z up; ``geometry_msgs/Twist`` velocities in m/s and rad/s, accelerations in
m/s². People's odometry: their ground position (z = 0) and velocity.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import math
import os
import sys

import numpy as np

from ..world.spec import EnvSpec
from .guard import yaw_of_quaternion

_ROS_PATH = os.environ.get("NASFM_ROS_PYTHONPATH", "/usr/lib/python3/dist-packages")
if _ROS_PATH not in sys.path:
    sys.path.append(_ROS_PATH)


class _Ros1Messages(importlib.abc.MetaPathFinder):
    """ROS 1's message packages (``*_msgs`` of the Debian folder) found there first.

    ROS 2's wheels (the ``ros2`` extra) install message packages of the same names
    (``std_msgs``, ``nav_msgs``, ``rosgraph_msgs``, ...) into the environment, which comes
    before the appended Debian folder: without this finder rospy would load ROS 2's classes.
    """

    def find_spec(self, name, path, target=None):
        if path is not None or not name.endswith("_msgs"):
            return None  # a submodule is found through its package's __path__
        return importlib.machinery.PathFinder.find_spec(name, [_ROS_PATH])


_ROS2 = sorted(
    m
    for m, mod in list(sys.modules.items())
    if m == "rclpy" or (m.endswith("_msgs") and _ROS_PATH not in str(getattr(mod, "__file__", "")))
)
if _ROS2:
    raise ImportError(
        f"ROS 2 is loaded in this process ({', '.join(_ROS2)}): ROS 1 (rospy) and ROS 2 nodes "
        "run in separate processes"
    )
sys.meta_path.insert(0, _Ros1Messages())

try:
    import rospy  # noqa: E402 (after the path is extended)
    from geometry_msgs.msg import AccelStamped, Point, Twist, Vector3
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool, ColorRGBA, String
    from visualization_msgs.msg import Marker, MarkerArray
except ImportError as exc:  # one line for the user, not a traceback
    raise ImportError(
        f"ROS 1 (rospy) is not importable from {_ROS_PATH}: install the Debian packages "
        "ros-core python3-rospy python3-nav-msgs python3-geometry-msgs "
        f"python3-visualization-msgs ({exc})"
    ) from None

__all__ = [
    "AccelStamped",
    "Bool",
    "Marker",
    "MarkerArray",
    "Odometry",
    "String",
    "Twist",
    "accel_msg",
    "env_markers",
    "live_markers",
    "odometry_msg",
    "orientation_of",
    "param",
    "read_odometry",
    "rospy",
    "stamp_of",
    "twist_msg",
    "yaw_of",
]


def stamp_of(msg) -> float:
    """The header stamp of a message, s."""
    return msg.header.stamp.to_sec()


def odometry_msg(stamp: float, position, velocity, frame_id: str, child: str) -> Odometry:
    """An ``Odometry`` at ``stamp`` s: world-frame position (m) and velocity (m/s), yaw 0.

    The twist is given in the world frame's axes (child frame aligned with the world: yaw 0).
    """
    msg = Odometry()
    msg.header.stamp = rospy.Time.from_sec(stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in position)
    msg.pose.pose.orientation.w = 1.0
    t = msg.twist.twist.linear
    t.x, t.y, t.z = (float(v) for v in velocity)
    return msg


def orientation_of(msg: Odometry) -> np.ndarray:
    """(4,) the orientation quaternion ``(x, y, z, w)`` of an odometry message."""
    q = msg.pose.pose.orientation
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def yaw_of(msg: Odometry) -> float:
    """rad, the yaw of an odometry's orientation (rotation about z)."""
    return yaw_of_quaternion(orientation_of(msg))


def read_odometry(msg: Odometry) -> tuple[float, np.ndarray, np.ndarray]:
    """(stamp s, world position (3,) m, world velocity (3,) m/s) of an odometry message.

    REP 105 gives the twist in the child (body) frame; it is rotated into the world by the yaw
    (roll and pitch of a multirotor at these speeds are ignored).
    """
    p = msg.pose.pose.position
    t = msg.twist.twist.linear
    c, s = math.cos(yaw_of(msg)), math.sin(yaw_of(msg))
    vel = np.array([c * t.x - s * t.y, s * t.x + c * t.y, t.z])
    return stamp_of(msg), np.array([p.x, p.y, p.z]), vel


def twist_msg(body_velocity: np.ndarray) -> Twist:
    """A ``Twist`` velocity setpoint in the body frame (x forward, y left, z up; yaw rate 0)."""
    msg = Twist()
    msg.linear = Vector3(*(float(v) for v in body_velocity))
    return msg


def accel_msg(stamp: float, accel_world: np.ndarray, frame_id: str) -> AccelStamped:
    """An ``AccelStamped`` acceleration setpoint (world frame, m/s²), stamped like its input."""
    msg = AccelStamped()
    msg.header.stamp = rospy.Time.from_sec(stamp)
    msg.header.frame_id = frame_id
    msg.accel.linear = Vector3(*(float(v) for v in accel_world))
    return msg


def _marker(mid: int, kind: int, frame_id: str, rgba, pos, scale, ns: str) -> Marker:
    m = Marker()
    m.header.frame_id = frame_id
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.position = Point(*(float(v) for v in pos))
    m.pose.orientation.w = 1.0
    m.scale = Vector3(*(float(v) for v in scale))
    m.color = ColorRGBA(*rgba)
    return m


def env_markers(env: EnvSpec, frame_id: str) -> MarkerArray:
    """The static obstacles (and the bounds' floor) of an environment, for RViz."""
    grey, green = (0.6, 0.6, 0.6, 1.0), (0.2, 0.6, 0.2, 0.8)
    out = MarkerArray()
    k = 0
    for w in env.walls:
        m = _marker(k, Marker.CUBE, frame_id, grey, w.center, w.size, "walls")
        m.pose.orientation.z, m.pose.orientation.w = math.sin(w.yaw / 2), math.cos(w.yaw / 2)
        out.markers.append(m)
        k += 1
    for t in env.trunks:
        centre = (t.center[0], t.center[1], t.height / 2)
        scale = (2 * t.radius, 2 * t.radius, t.height)
        out.markers.append(_marker(k, Marker.CYLINDER, frame_id, grey, centre, scale, "trunks"))
        k += 1
    for c in env.canopies:
        scale = (2 * c.radius,) * 3
        out.markers.append(_marker(k, Marker.SPHERE, frame_id, green, c.center, scale, "canopies"))
        k += 1
    return out


def live_markers(frame_id: str, drone, predicted, accel) -> MarkerArray:
    """The companion's predicted centre point (sphere) and the command (arrow from the drone)."""
    out = MarkerArray()
    if predicted is not None and np.isfinite(predicted).all():
        pos = (predicted[0], predicted[1], 1.2)
        out.markers.append(
            _marker(0, Marker.SPHERE, frame_id, (0.1, 0.4, 1.0, 0.9), pos, (0.2,) * 3, "predicted")
        )
    arrow = _marker(1, Marker.ARROW, frame_id, (1.0, 0.3, 0.1, 1.0), (0, 0, 0), (0.05, 0.1, 0.1),
                    "command")  # fmt: skip
    start = np.asarray(drone, dtype=np.float64)
    end = start + 0.3 * np.asarray(accel, dtype=np.float64)
    arrow.points = [Point(*start.tolist()), Point(*end.tolist())]
    out.markers.append(arrow)
    return out


def param(name: str, default):
    """A private ROS parameter ``~name`` (``_name:=value`` on the command line)."""
    return rospy.get_param(f"~{name}", default)
