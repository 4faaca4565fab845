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

from ..sim.range_sensor import MAX_RAYS
from ..world.spec import EnvSpec
from .guard import yaw_of_quaternion

#: The most points (beams, returns, people) a message may carry: a range scan's most rays.
MAX_POINTS = MAX_RAYS
#: ``sensor_msgs/PointField`` datatypes read as coordinates (FLOAT32, FLOAT64).
_FLOATS = {7: "f4", 8: "f8"}

__all__ = [
    "Messages",
    "MAX_POINTS",
    "accel_msg",
    "cloud_msg",
    "env_markers",
    "live_markers",
    "odometry_msg",
    "orientation_of",
    "poses_msg",
    "read_accel",
    "read_cloud",
    "read_odometry",
    "read_poses",
    "read_scan",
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
    PointCloud2: Any = None
    PointField: Any = None
    PoseArray: Any = None
    Pose: Any = None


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


def read_scan(msg: Any) -> np.ndarray:
    """(R, 3) m, a ``sensor_msgs/LaserScan``'s returns in its (body) frame: beam ``i`` at
    ``angle_min + i * angle_increment`` in the x-y plane; a range outside
    ``[range_min, range_max]`` or not finite is no return (NaN), as the message defines.

    Raises:
        ValueError: more than :data:`MAX_POINTS` beams, or angles that are not finite (one
            line naming the field).
    """
    ranges = np.asarray(msg.ranges, dtype=np.float64).reshape(-1)
    if ranges.size > MAX_POINTS:
        raise ValueError(f"ranges: {ranges.size} beams, more than {MAX_POINTS}")
    fields = {k: float(getattr(msg, k)) for k in ("angle_min", "angle_increment", "range_min",
                                                   "range_max")}  # fmt: skip
    bad = [k for k, v in fields.items() if not math.isfinite(v)]
    if bad:
        raise ValueError(f"{bad[0]}: {fields[bad[0]]!r} is not finite")
    a = fields["angle_min"] + fields["angle_increment"] * np.arange(ranges.size)
    keep = np.isfinite(ranges) & (ranges >= fields["range_min"]) & (ranges <= fields["range_max"])
    r = np.where(keep, ranges, np.nan)
    return np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r) * r], axis=1)


def read_cloud(msg: Any) -> np.ndarray:
    """(R, 3) m, the ``x, y, z`` of a ``sensor_msgs/PointCloud2`` (FLOAT32 or FLOAT64 fields,
    either byte order, any point step); a point with a coordinate that is not finite is no
    return (NaN).

    Raises:
        ValueError: no ``x``, ``y``, ``z`` float fields, a layout that does not fit its data,
            or more than :data:`MAX_POINTS` points (one line naming the field).
    """
    fields = {f.name: f for f in msg.fields}
    missing = [k for k in "xyz" if k not in fields]
    if missing:
        raise ValueError(f"fields: no {missing[0]!r} field")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for k in "xyz":
        f = fields[k]
        if f.datatype not in _FLOATS or f.count not in (0, 1):
            raise ValueError(f"fields: {k!r} is datatype {f.datatype} x {f.count}, not one float")
        names.append(k)
        formats.append(order + _FLOATS[f.datatype])
        offsets.append(int(f.offset))
    n, step, row = int(msg.width) * int(msg.height), int(msg.point_step), int(msg.row_step)
    data = bytes(msg.data)
    if n > MAX_POINTS:
        raise ValueError(f"width x height: {n} points, more than {MAX_POINTS}")
    ends = [o + np.dtype(f).itemsize for o, f in zip(offsets, formats, strict=True)]
    if n and (step < max(ends) or row < step * int(msg.width) or len(data) < row * int(msg.height)):
        raise ValueError(f"point_step {step}, row_step {row}: do not fit {len(data)} bytes of "
                         f"{n} points")  # fmt: skip
    if n == 0:
        return np.zeros((0, 3))
    kind = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    rows = [np.frombuffer(data, kind, int(msg.width), r * row) for r in range(int(msg.height))]
    flat = np.concatenate(rows)
    pts = np.stack([flat[k].astype(np.float64) for k in "xyz"], axis=1)
    pts[~np.isfinite(pts).all(axis=1)] = np.nan
    return pts


def cloud_msg(M: Messages, stamp: float, frame_id: str, points: np.ndarray) -> Any:
    """A ``sensor_msgs/PointCloud2`` of ``points`` (R, 3) m: one row, FLOAT32 ``x, y, z``,
    little-endian, NaN where a beam has no return (``is_dense`` false)."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    msg = M.PointCloud2()
    msg.header.stamp = M.time(stamp)
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, int(pts.shape[0])
    msg.fields = [M.PointField(name=k, offset=4 * i, datatype=7, count=1)
                  for i, k in enumerate("xyz")]  # fmt: skip
    msg.is_bigendian, msg.point_step, msg.row_step = False, 12, 12 * int(pts.shape[0])
    msg.data = pts.tobytes()
    msg.is_dense = bool(np.isfinite(pts).all())
    return msg


def poses_msg(M: Messages, stamp: float, frame_id: str, positions: np.ndarray) -> Any:
    """A ``geometry_msgs/PoseArray`` of people detected at ground ``positions`` (N, 2) m
    (z 0, no rotation)."""
    msg = M.PoseArray()
    msg.header.stamp = M.time(stamp)
    msg.header.frame_id = frame_id
    poses = []
    for x, y in np.asarray(positions, dtype=np.float64).reshape(-1, 2):
        pose = M.Pose()
        pose.position = _point(M, (x, y, 0.0))
        pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg


def read_poses(msg: Any) -> np.ndarray:
    """(N, 2) m, the ground positions of a ``geometry_msgs/PoseArray`` (z ignored).

    Raises:
        ValueError: more than :data:`MAX_POINTS` poses (one line).
    """
    if len(msg.poses) > MAX_POINTS:
        raise ValueError(f"poses: {len(msg.poses)} people, more than {MAX_POINTS}")
    return np.array([(p.position.x, p.position.y) for p in msg.poses],
                    dtype=np.float64).reshape(-1, 2)  # fmt: skip
