"""Episodes as ROS 1 bags and back, with the pure-Python ``rosbags`` (no ROS install needed).

:func:`write_bag` (``nasfm export bag EP.parquet --out EP.bag``) writes, stamped
``start + frame * dt``:

=========================  ==================================  ===============================
topic                      type                                contents
=========================  ==================================  ===============================
``/drone/odom``            ``nav_msgs/Odometry``               drone position / velocity
``/companion/odom``        ``nav_msgs/Odometry``               companion (z = 0)
``/bot{i}/odom``           ``nav_msgs/Odometry``               bot ``i`` = 1.. (z = 0)
``/cmd_accel``             ``geometry_msgs/AccelStamped``      the commanded acceleration
``/nasfm/markers/static``  ``visualization_msgs/MarkerArray``  obstacles (once, at the start)
``/nasfm/contact``         ``std_msgs/Int8``                   contact bits of each frame
``/nasfm/episode``         ``std_msgs/String``                 JSON: environment YAML,
                                                               controller, outcome, seed
=========================  ==================================  ===============================

World frame ``world``, z up (REP 103), SI units; odometry twists in the world's axes (yaw 0).

:func:`read_bag` (``nasfm import bag``) resamples the odometry of a bag (a recorded real flight
at any rate, or one of ours) onto a 30 Hz grid from the drone's first to its last message
(linear interpolation; the commands and contact bits held from their last message) and builds an
:class:`~nasfm.sim.episode.Episode` that ``nasfm replay`` and the metric read. The environment
comes from ``/nasfm/episode`` or is given; a bag of ours comes back as the same episode within
float precision.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from ..config import SimParams
from ..sim.episode import Episode
from ..sim.state import Outcome
from ..world.spec import EnvSpec, dump_env, parse_env

__all__ = ["BagError", "read_bag", "write_bag"]

TS = get_typestore(Stores.ROS1_NOETIC)
_T = TS.types
ODOM, ACCEL = "nav_msgs/msg/Odometry", "geometry_msgs/msg/AccelStamped"
MARKERS = "visualization_msgs/msg/MarkerArray"
FRAME = "world"


class BagError(ValueError):
    """A bag that cannot be read as an episode (``"<path>: <what>"``)."""


def _time(t: float):
    sec = math.floor(t)
    return _T["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int(round((t - sec) * 1e9)))


def _header(t: float, seq: int = 0):
    return _T["std_msgs/msg/Header"](seq=seq, stamp=_time(t), frame_id=FRAME)


def _vec(kind: str, v):
    return _T[f"geometry_msgs/msg/{kind}"](*(float(x) for x in v))


def _odometry(t: float, pos, vel, child: str):
    pose = _T["geometry_msgs/msg/Pose"](_vec("Point", pos), _vec("Quaternion", (0, 0, 0, 1)))
    twist = _T["geometry_msgs/msg/Twist"](_vec("Vector3", vel), _vec("Vector3", (0, 0, 0)))
    cov = np.zeros(36)
    return _T[ODOM](
        _header(t),
        child,
        _T["geometry_msgs/msg/PoseWithCovariance"](pose, cov),
        _T["geometry_msgs/msg/TwistWithCovariance"](twist, cov),
    )


def _marker(mid: int, kind: int, pos, scale, rgba, quat=(0.0, 0.0, 0.0, 1.0)):
    M = _T["visualization_msgs/msg/Marker"]
    pose = _T["geometry_msgs/msg/Pose"](_vec("Point", pos), _vec("Quaternion", quat))
    return M(_header(0.0), "obstacles", mid, kind, M.ADD, pose, _vec("Vector3", scale),
             _T["std_msgs/msg/ColorRGBA"](*rgba), _T["builtin_interfaces/msg/Duration"](0, 0),
             False, [], [], "", "", False)  # fmt: skip


def _markers(env: EnvSpec):
    M = _T["visualization_msgs/msg/Marker"]
    grey, green = (0.6, 0.6, 0.6, 1.0), (0.2, 0.6, 0.2, 0.8)
    out = []
    for w in env.walls:
        quat = (0.0, 0.0, math.sin(w.yaw / 2), math.cos(w.yaw / 2))
        out.append(_marker(len(out), M.CUBE, w.center, w.size, grey, quat))
    for t in env.trunks:
        pos, d = (t.center[0], t.center[1], t.height / 2), 2 * t.radius
        out.append(_marker(len(out), M.CYLINDER, pos, (d, d, t.height), grey))
    for c in env.canopies:
        out.append(_marker(len(out), M.SPHERE, c.center, (2 * c.radius,) * 3, green))
    return _T[MARKERS](out)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def write_bag(ep: Episode, path: str | os.PathLike[str], start: float = 1.0) -> Path:
    """Write ``ep`` as a ROS 1 bag (see the module docstring); atomic; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.bag")
    tmp.unlink(missing_ok=True)
    P = ep.people_pos.shape[1]
    info = {"env": dump_env(ep.env), "controller": ep.controller,
            "outcome": Outcome(ep.outcome).name, "seed": ep.seed}  # fmt: skip
    try:
        with Writer(tmp) as w:
            c = {
                "drone": w.add_connection("/drone/odom", ODOM, typestore=TS),
                "people": [w.add_connection("/companion/odom" if i == 0 else f"/bot{i}/odom",
                                            ODOM, typestore=TS) for i in range(P)],
                "cmd": w.add_connection("/cmd_accel", ACCEL, typestore=TS),
                "markers": w.add_connection("/nasfm/markers/static", MARKERS, typestore=TS,
                                            latching=1),
                "contact": w.add_connection("/nasfm/contact", "std_msgs/msg/Int8", typestore=TS),
                "episode": w.add_connection("/nasfm/episode", "std_msgs/msg/String",
                                            typestore=TS, latching=1),
            }  # fmt: skip
            t0 = _ns(start)
            w.write(c["episode"], t0, TS.serialize_ros1(_T["std_msgs/msg/String"](json.dumps(info)),
                                                        "std_msgs/msg/String"))  # fmt: skip
            w.write(c["markers"], t0, TS.serialize_ros1(_markers(ep.env), MARKERS))
            for k in range(ep.frames):
                t = start + k * ep.dt
                stamp = _ns(t)
                for i in range(P):
                    msg = _odometry(t, (*ep.people_pos[k, i], 0.0), (*ep.people_vel[k, i], 0.0),
                                    "companion" if i == 0 else f"bot{i}")  # fmt: skip
                    w.write(c["people"][i], stamp, TS.serialize_ros1(msg, ODOM))
                msg = _odometry(t, ep.drone_pos[k], ep.drone_vel[k], "drone")
                w.write(c["drone"], stamp, TS.serialize_ros1(msg, ODOM))
                acc = _T[ACCEL](_header(t), _T["geometry_msgs/msg/Accel"](
                    _vec("Vector3", ep.drone_acc[k]), _vec("Vector3", (0, 0, 0))))  # fmt: skip
                w.write(c["cmd"], stamp, TS.serialize_ros1(acc, ACCEL))
                w.write(c["contact"], stamp, TS.serialize_ros1(
                    _T["std_msgs/msg/Int8"](int(ep.contact[k])), "std_msgs/msg/Int8"))  # fmt: skip
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _series(rows: list) -> tuple[np.ndarray, np.ndarray]:
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=np.float64)


def _interp(t: np.ndarray, grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(grid, t, values[:, j]) for j in range(values.shape[1])], axis=1)


def _hold(t: np.ndarray, grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    idx = np.clip(np.searchsorted(t, grid + 1e-6, side="right") - 1, 0, None)
    return values[idx]


def read_bag(
    path: str | os.PathLike[str], env: EnvSpec | None = None, dt: float = SimParams().dt
) -> Episode:
    """Read a bag (see the module docstring) back into an episode.

    Raises:
        BagError: unreadable bag, no drone odometry, a missing person, or no environment.
    """
    path = Path(path)
    odom: dict[str, list] = {}
    cmds, contact, info = [], [], None
    try:
        with Reader(path) as r:
            for conn, _, raw in r.messages():
                if conn.msgtype == ODOM:
                    m = TS.deserialize_ros1(raw, ODOM)
                    p, v = m.pose.pose.position, m.twist.twist.linear
                    odom.setdefault(conn.topic, []).append(
                        (_stamp(m), (p.x, p.y, p.z, v.x, v.y, v.z))
                    )
                elif conn.topic == "/cmd_accel" and conn.msgtype == ACCEL:
                    m = TS.deserialize_ros1(raw, ACCEL)
                    a = m.accel.linear
                    cmds.append((_stamp(m), (a.x, a.y, a.z)))
                elif conn.topic == "/nasfm/contact":
                    contact.append((None, TS.deserialize_ros1(raw, conn.msgtype).data))
                elif conn.topic == "/nasfm/episode":
                    info = json.loads(TS.deserialize_ros1(raw, conn.msgtype).data)
    except Exception as exc:  # rosbags raises its own reader errors and struct errors
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise BagError(f"{path}: cannot be read as a ROS 1 bag ({first})") from None
    if "/drone/odom" not in odom:
        raise BagError(f"{path}: /drone/odom: no drone odometry in the bag")
    if env is None:
        if info is None:
            raise BagError(f"{path}: /nasfm/episode: no environment in the bag (give --env)")
        env = parse_env(yaml.safe_load(info["env"]), f"{path}:/nasfm/episode")
    t, drone = _series(odom["/drone/odom"])
    frames = int(math.floor((t[-1] - t[0]) / dt + 1e-6)) + 1
    grid = t[0] + dt * np.arange(frames)
    d = _interp(t, grid, drone)
    topics = ["/companion/odom"] + [f"/bot{i}/odom" for i in range(1, 1 + len(env.bots))]
    pp, pv = np.zeros((frames, len(topics), 2)), np.zeros((frames, len(topics), 2))
    for i, topic in enumerate(topics):
        if topic not in odom:
            raise BagError(f"{path}: {topic}: no odometry of person {i} in the bag")
        tp, values = _series(odom[topic])
        s = _interp(tp, grid, values)
        pp[:, i], pv[:, i] = s[:, 0:2], s[:, 3:5]
    acc = np.zeros((frames, 3))
    if cmds:
        tc, values = _series(cmds)
        acc = _hold(tc, grid, values)
    bits = np.zeros(frames, dtype=np.int8)
    if len(contact) == len(drone):
        bits = np.array([c for _, c in contact], dtype=np.int8)[:frames]
    outcome = Outcome[info["outcome"]] if info else Outcome.TIMEOUT
    controller = info["controller"] if info else f"bag:{path.name}"
    return Episode(env, controller, outcome, d[:, :3], d[:, 3:], acc, pp, pv, bits,
                   seed=info.get("seed") if info else None, dt=dt)  # fmt: skip
