"""Episodes as ROS bags and back (ROS 1 ``.bag``, ROS 2 rosbag2 in MCAP ``.mcap``), with the
pure-Python ``rosbags`` (no ROS install needed).

:func:`write_bag` (``nasfm export bag EP.parquet --out EP.bag`` or ``--out EP.mcap``) writes,
stamped ``start + frame * dt`` (header stamps and record times alike, to the nanosecond):

=========================  ==================================  ===============================
topic                      type                                contents
=========================  ==================================  ===============================
``/drone/odom``            ``nav_msgs/Odometry``               drone position / velocity
``/companion/odom``        ``nav_msgs/Odometry``               companion (z = 0)
``/bot{i}/odom``           ``nav_msgs/Odometry``               bot ``i`` = 1.. (z = 0)
``/cmd_accel``             ``geometry_msgs/AccelStamped``      the commanded acceleration
                                                               (``command="velocity"``:
                                                               ``/cmd_vel`` ``Twist``)
``/nasfm/markers/static``  ``visualization_msgs/MarkerArray``  obstacles (once, at the start)
``/nasfm/contact``         ``std_msgs/Int8``                   contact bits of each frame
``/nasfm/episode``         ``std_msgs/String``                 JSON: environment YAML,
                                                               controller, outcome, seed
=========================  ==================================  ===============================

World frame ``world``, z up (REP 103), SI units; odometry twists in the world's axes (yaw 0).
A ``.mcap`` file is one rosbag2 file in MCAP (profile ``ros2``, CDR messages with their
``ros2msg`` schemas, the rosbag2 metadata inside): Foxglove opens it, ``ros2 bag info`` /
``play`` read it.

The import (:func:`nasfm.deploy.bag_read.read_bag`) reads either kind back, the commands from
the topic the controller publishes.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from ..io_utils import atomic_path
from ..sim.episode import Episode
from ..sim.state import Outcome
from ..world.spec import EnvSpec, dump_env

__all__ = ["ACCEL", "FRAME", "ODOM", "TWIST", "BagError", "Store", "bag_kind", "ns", "write_bag"]

ODOM, ACCEL = "nav_msgs/msg/Odometry", "geometry_msgs/msg/AccelStamped"
TWIST = "geometry_msgs/msg/Twist"
MARKERS = "visualization_msgs/msg/MarkerArray"
INT8, STRING = "std_msgs/msg/Int8", "std_msgs/msg/String"
FRAME = "world"
_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8}


def ns(t: float) -> int:
    """The nanosecond of ``t`` s (every stamp and record time of a bag written here)."""
    return int(round(t * 1e9))


class BagError(ValueError):
    """A bag that cannot be written or read as an episode (``"<path>: <what>"``)."""


def bag_kind(path: Path) -> int:
    """1 for a ROS 1 bag (``.bag``), 2 for ROS 2 (a ``.mcap`` file or a rosbag2 folder)."""
    if path.suffix == ".bag":
        return 1
    if path.suffix == ".mcap" or path.is_dir():
        return 2
    raise BagError(f"{path}: a bag is a .bag file (ROS 1) or a .mcap file (ROS 2)")


class Store:
    """The message types of one ROS version (``ros`` 1 or 2) and their serialisation."""

    def __init__(self, ros: int) -> None:
        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_JAZZY)
        self._blanks: dict[str, Any] = {}

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros == 1:
            return self.ts.serialize_ros1(msg, msgtype)
        return self.ts.serialize_cdr(msg, msgtype)

    def _zero(self, node: tuple) -> Any:
        kind, spec = node
        if kind == Nodetype.BASE:
            name = spec[0]
            return {"string": "", "bool": False}.get(name, 0.0 if name.startswith("float") else 0)
        if kind == Nodetype.NAME:
            return self.msg(spec)
        inner, size = spec
        numeric = inner[0] == Nodetype.BASE and inner[1][0] != "string"
        if numeric:
            dtype = _NUMPY.get(inner[1][0], inner[1][0])
            return np.zeros(size if kind == Nodetype.ARRAY else 0, dtype=dtype)
        return [self._zero(inner) for _ in range(size if kind == Nodetype.ARRAY else 0)]

    def msg(self, msgtype: str, **fields: Any) -> Any:
        """A message of ``msgtype``: every field zero (empty) but ``fields``."""
        if msgtype not in self._blanks:
            _, defs = self.ts.fielddefs[msgtype]
            self._blanks[msgtype] = {name: node for name, node in defs}
        values = {name: fields[name] if name in fields else self._zero(node)
                  for name, node in self._blanks[msgtype].items()}  # fmt: skip
        return self.ts.types[msgtype](**values)

    def header(self, t: float) -> Any:
        """A header stamped ``t`` s (the nanosecond of :func:`ns`, as the record time)."""
        sec, nanosec = divmod(ns(t), 1_000_000_000)
        stamp = self.msg("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
        return self.msg("std_msgs/msg/Header", stamp=stamp, frame_id=FRAME)

    def vec(self, kind: str, values) -> Any:
        names = ("x", "y", "z", "w")[: len(values)]
        return self.msg(
            f"geometry_msgs/msg/{kind}", **{n: float(v) for n, v in zip(names, values, strict=True)}
        )

    def odometry(self, t: float, pos, vel, child: str) -> Any:
        pose = self.msg("geometry_msgs/msg/Pose", position=self.vec("Point", pos),
                        orientation=self.vec("Quaternion", (0, 0, 0, 1)))  # fmt: skip
        twist = self.msg("geometry_msgs/msg/Twist", linear=self.vec("Vector3", vel))
        return self.msg(
            ODOM, header=self.header(t), child_frame_id=child,
            pose=self.msg("geometry_msgs/msg/PoseWithCovariance", pose=pose),
            twist=self.msg("geometry_msgs/msg/TwistWithCovariance", twist=twist),
        )  # fmt: skip

    def accel(self, t: float, a) -> Any:
        accel = self.msg("geometry_msgs/msg/Accel", linear=self.vec("Vector3", a))
        return self.msg(ACCEL, header=self.header(t), accel=accel)

    def markers(self, env: EnvSpec) -> Any:
        """The static obstacles as a MarkerArray (RViz / Foxglove)."""
        M = self.ts.types["visualization_msgs/msg/Marker"]
        grey, green = (0.6, 0.6, 0.6, 1.0), (0.2, 0.6, 0.2, 0.8)
        shapes = [(M.CUBE, w.center, w.size, grey, (0.0, 0.0, math.sin(w.yaw / 2),
                   math.cos(w.yaw / 2))) for w in env.walls]  # fmt: skip
        shapes += [(M.CYLINDER, (t.center[0], t.center[1], t.height / 2),
                    (2 * t.radius, 2 * t.radius, t.height), grey, (0, 0, 0, 1))
                   for t in env.trunks]  # fmt: skip
        shapes += [(M.SPHERE, c.center, (2 * c.radius,) * 3, green, (0, 0, 0, 1))
                   for c in env.canopies]  # fmt: skip
        out = []
        for mid, (kind, pos, scale, rgba, quat) in enumerate(shapes):
            pose = self.msg("geometry_msgs/msg/Pose", position=self.vec("Point", pos),
                            orientation=self.vec("Quaternion", quat))  # fmt: skip
            color = self.msg(
                "std_msgs/msg/ColorRGBA", **dict(zip("rgba", map(float, rgba), strict=True))
            )
            out.append(self.msg("visualization_msgs/msg/Marker", header=self.header(0.0),
                                ns="obstacles", id=mid, type=kind, action=M.ADD, pose=pose,
                                scale=self.vec("Vector3", scale), color=color))  # fmt: skip
        return self.msg(MARKERS, markers=out)


class _Bag:
    """One open writer of either kind: ``connect(topic, type)``, ``write(conn, t, msg)``."""

    def __init__(self, writer: Any, store: Store) -> None:
        self.writer, self.store = writer, store

    def connect(self, topic: str, msgtype: str, latched: bool = False) -> tuple[Any, str]:
        extra = {"latching": 1} if latched and self.store.ros == 1 else {}
        conn = self.writer.add_connection(topic, msgtype, typestore=self.store.ts, **extra)
        return conn, msgtype

    def write(self, conn: tuple[Any, str], t: float, msg: Any) -> None:
        self.writer.write(conn[0], ns(t), self.store.serialize(msg, conn[1]))


def _write(bag: _Bag, ep: Episode, start: float, command: str, cmd_topic: str) -> None:
    s = bag.store
    P = ep.people_pos.shape[1]
    info = {"env": dump_env(ep.env), "controller": ep.controller,
            "outcome": Outcome(ep.outcome).name, "seed": ep.seed}  # fmt: skip
    drone = bag.connect("/drone/odom", ODOM)
    people = [bag.connect("/companion/odom" if i == 0 else f"/bot{i}/odom", ODOM)
              for i in range(P)]  # fmt: skip
    cmd = bag.connect(cmd_topic, ACCEL if command == "acceleration" else TWIST)
    markers = bag.connect("/nasfm/markers/static", MARKERS, latched=True)
    contact = bag.connect("/nasfm/contact", INT8)
    episode = bag.connect("/nasfm/episode", STRING, latched=True)
    bag.write(episode, start, s.msg(STRING, data=json.dumps(info)))
    bag.write(markers, start, s.markers(ep.env))
    for k in range(ep.frames):
        t = start + k * ep.dt
        for i in range(P):
            bag.write(people[i], t, s.odometry(t, (*ep.people_pos[k, i], 0.0),
                                               (*ep.people_vel[k, i], 0.0),
                                               "companion" if i == 0 else f"bot{i}"))  # fmt: skip
        bag.write(drone, t, s.odometry(t, ep.drone_pos[k], ep.drone_vel[k], "drone"))
        if command == "acceleration":
            bag.write(cmd, t, s.accel(t, ep.drone_acc[k]))
        else:  # the setpoint v + a dt a velocity-mode controller sends (body = world: yaw 0)
            v_sp = ep.drone_vel[k] + ep.drone_acc[k] * ep.dt
            bag.write(cmd, t, s.msg(TWIST, linear=s.vec("Vector3", v_sp)))
        bag.write(contact, t, s.msg(INT8, data=int(ep.contact[k])))


#: The command topic of each kind of command, as the controller node publishes it.
COMMAND_TOPIC = {"acceleration": "/cmd_accel", "velocity": "/cmd_vel"}


def write_bag(
    ep: Episode,
    path: str | os.PathLike[str],
    start: float = 1.0,
    command: str = "acceleration",
    cmd_topic: str | None = None,
) -> Path:
    """Write ``ep`` as a bag (see the module docstring): ROS 1 for ``.bag``, ROS 2 (rosbag2
    in MCAP) for ``.mcap``; whole or not at all; returns the path.

    Args:
        command: ``acceleration`` (AccelStamped, the episode's commands) or ``velocity``
            (Twist velocity setpoints ``v + a dt``, as the controller's default mode sends).
        cmd_topic: the command's topic (default ``/cmd_accel`` or ``/cmd_vel``).

    Raises:
        BagError: another suffix or command.
    """
    path = Path(path)
    if path.suffix not in (".bag", ".mcap"):
        raise BagError(f"{path}: a bag is a .bag file (ROS 1) or a .mcap file (ROS 2)")
    if command not in COMMAND_TOPIC:
        raise BagError(f"{path}: command {command!r}: acceleration or velocity")
    topic = cmd_topic or COMMAND_TOPIC[command]
    store = Store(1 if path.suffix == ".bag" else 2)
    with atomic_path(path) as tmp:
        if store.ros == 1:
            tmp.unlink()  # (the writer makes its file)
            with Writer1(tmp) as w:
                _write(_Bag(w, store), ep, start, command, topic)
        else:  # rosbag2 writes a folder <stem>/<stem>.mcap (its metadata.yaml is in the file too)
            folder = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
            try:
                with Writer2(folder / path.stem, version=9,
                             storage_plugin=StoragePlugin.MCAP) as w:  # fmt: skip
                    _write(_Bag(w, store), ep, start, command, topic)
                os.replace(folder / path.stem / f"{path.stem}.mcap", tmp)
            finally:
                shutil.rmtree(folder, ignore_errors=True)
    return path
