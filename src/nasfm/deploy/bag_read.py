"""Bags back into episodes (``nasfm import bag``): ROS 1 ``.bag`` and ROS 2 (a ``.mcap`` file or a
rosbag2 folder) alike, through ``rosbags``' reader.

:func:`read_bag` resamples the odometry of a bag (a recorded real flight at any rate, or one
of ours) onto a grid of ``dt`` from the drone's first message to its last: linear
interpolation, or the messages themselves when the drone's stamps already lie on the grid
(within 1 µs: a bag of ours, whose episode then comes back with its frames, times and contact
bits exactly and its states to the bit). Odometry twists are in the child (body) frame (REP
105), rotated into the world by the yaw. The command of each frame is the last one before it
(zero before the first), read from the topic the controller publishes:

- ``geometry_msgs/AccelStamped`` (``mode: acceleration``, default topic ``/cmd_accel``): the
  acceleration (world frame), by its header stamp;
- ``geometry_msgs/Twist`` (``mode: velocity``, the default, topic ``/cmd_vel``): a velocity
  setpoint in the body frame, by its record time, rotated into the world by the drone's yaw
  and turned into the acceleration the simulator flies for it, ``(v_sp - v) / dt`` within the
  vehicle's ``a_max``.

``cmd_topic`` names the topic (remapped controllers); by default ``/cmd_accel``, else
``/cmd_vel``. Contact bits (``/nasfm/contact``) are held by record time. The environment
comes from ``/nasfm/episode`` or is given.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from ..config import SimParams
from ..sim.episode import Episode
from ..sim.state import Outcome
from ..world.spec import EnvSpec, parse_env
from .bag import ACCEL, ODOM, TWIST, BagError, Store, bag_kind
from .guard import yaw_of_quaternion

__all__ = ["COMMAND_TOPICS", "read_bag"]

#: The command topics looked for, in order, when none is named.
COMMAND_TOPICS = ("/cmd_accel", "/cmd_vel")
_COMMANDS = {ACCEL: "acceleration", TWIST: "velocity setpoint"}
#: ns, how far a stamp may lie from the grid and still be on it.
_ON_GRID_NS = 1000


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _command_topic(path: Path, types: dict[str, str], given: str | None) -> str | None:
    if given is not None:
        if given not in types:
            raise BagError(
                f"{path}: {given}: no such topic in the bag ({', '.join(sorted(types))})"
            )
        if types[given] not in _COMMANDS:
            raise BagError(f"{path}: {given}: {types[given]} is not a command "
                           f"({', '.join(_COMMANDS)})")  # fmt: skip
        return given
    return next((t for t in COMMAND_TOPICS if types.get(t) in _COMMANDS), None)


def _odometry(msg) -> tuple[float, ...]:
    """(x, y, z, vx, vy, vz, yaw): the pose, and the twist rotated into the world."""
    p, t, q = msg.pose.pose.position, msg.twist.twist.linear, msg.pose.pose.orientation
    yaw = yaw_of_quaternion((q.x, q.y, q.z, q.w)) if (q.x, q.y, q.z, q.w) != (0, 0, 0, 0) else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    return (p.x, p.y, p.z, c * t.x - s * t.y, s * t.x + c * t.y, t.z, yaw)


def _messages(path: Path, cmd_topic: str | None):
    """(odometry by topic, commands, contacts, episode info, the command topic and type) of a
    bag; each series a list of (ns, values)."""
    kind = bag_kind(path)
    odom: dict[str, list] = {}
    cmds, contact, info = [], [], None
    try:
        with AnyReader([path], default_typestore=Store(kind).ts) as r:
            types = {c.topic: c.msgtype for c in r.connections}
            topic = _command_topic(path, types, cmd_topic)
            for conn, t_ns, raw in r.messages():
                if conn.msgtype == ODOM:
                    m = r.deserialize(raw, ODOM)
                    odom.setdefault(conn.topic, []).append((_stamp_ns(m), _odometry(m)))
                elif conn.topic == topic:
                    m = r.deserialize(raw, conn.msgtype)
                    if conn.msgtype == ACCEL:
                        a = m.accel.linear
                        cmds.append((_stamp_ns(m), (a.x, a.y, a.z)))
                    else:
                        cmds.append((int(t_ns), (m.linear.x, m.linear.y, m.linear.z)))
                elif conn.topic == "/nasfm/contact":
                    contact.append((int(t_ns), (r.deserialize(raw, conn.msgtype).data,)))
                elif conn.topic == "/nasfm/episode":
                    info = json.loads(r.deserialize(raw, conn.msgtype).data)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises its own reader errors and struct errors
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise BagError(f"{path}: cannot be read as a ROS {kind} bag ({first})") from None
    return odom, cmds, contact, info, (topic, types.get(topic) if topic else None)


def _series(rows: list) -> tuple[np.ndarray, np.ndarray]:
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows],
                                                                    dtype=np.float64)  # fmt: skip


class _Grid:
    """The frames' times (ns) from the drone's stamps: the stamps themselves when on the grid."""

    def __init__(self, stamps: np.ndarray, dt: float) -> None:
        self.t0 = int(stamps[0])
        step = np.round(np.arange(len(stamps)) * dt * 1e9).astype(np.int64)
        if np.all(np.abs(stamps - self.t0 - step) <= _ON_GRID_NS):
            self.ns = stamps
        else:
            frames = int(math.floor((stamps[-1] - self.t0) / (dt * 1e9) + 1e-6)) + 1
            self.ns = self.t0 + np.round(np.arange(frames) * dt * 1e9).astype(np.int64)
        self.s = (self.ns - self.t0) * 1e-9

    def interp(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        x = (t - self.t0) * 1e-9
        return np.stack([np.interp(self.s, x, values[:, j]) for j in range(values.shape[1])], 1)

    def hold(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """The last value at or before each frame (zero before the first)."""
        idx = np.searchsorted(t, self.ns + _ON_GRID_NS, side="right") - 1
        out = values[np.clip(idx, 0, None)]
        out[idx < 0] = 0
        return out


def _twist_accel(v_sp: np.ndarray, yaw: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """(T, 3) m/s²: body-frame velocity setpoints ``v_sp`` of a drone at ``yaw`` flying at
    ``v`` (world) as the acceleration the simulator flies for them, within ``a_max``."""
    c, s = np.cos(yaw), np.sin(yaw)
    world = np.stack([c * v_sp[:, 0] - s * v_sp[:, 1], s * v_sp[:, 0] + c * v_sp[:, 1],
                      v_sp[:, 2]], 1)  # fmt: skip
    a_max = SimParams().a_max
    accel = np.clip((world - v) / dt, -a_max, a_max)
    return np.where(np.isfinite(accel), accel, 0.0)


def read_bag(
    path: str | os.PathLike[str],
    env: EnvSpec | None = None,
    dt: float = SimParams().dt,
    cmd_topic: str | None = None,
    say: Callable[[str], None] | None = None,
) -> Episode:
    """Read a bag (see the module docstring) back into an episode.

    Args:
        cmd_topic: the command topic (None: ``/cmd_accel``, else ``/cmd_vel``).
        say: told, in one line, when the bag has no command topic (accelerations zero).

    Raises:
        BagError: unreadable bag, no drone odometry, a missing person, non-finite odometry, a
            command topic that is not there or not a command, or no environment.
    """
    path = Path(path)
    odom, cmds, contact, info, (topic, cmd_type) = _messages(path, cmd_topic)
    if "/drone/odom" not in odom:
        raise BagError(f"{path}: /drone/odom: no drone odometry in the bag")
    if env is None:
        if info is None:
            raise BagError(f"{path}: /nasfm/episode: no environment in the bag (give --env)")
        env = parse_env(yaml.safe_load(info["env"]), f"{path}:/nasfm/episode")
    topics = ["/companion/odom"] + [f"/bot{i}/odom" for i in range(1, 1 + len(env.bots))]
    for i, name in enumerate(topics):
        if name not in odom:
            raise BagError(f"{path}: {name}: no odometry of person {i} in the bag")
    for name in ["/drone/odom", *topics]:
        if not np.isfinite(np.array([v for _, v in odom[name]], dtype=np.float64)).all():
            raise BagError(f"{path}: {name}: odometry that is not finite")
    t, drone = _series(odom["/drone/odom"])
    grid = _Grid(t, dt)
    d = grid.interp(t, drone)
    pp, pv = np.zeros((len(grid.ns), len(topics), 2)), np.zeros((len(grid.ns), len(topics), 2))
    for i, name in enumerate(topics):
        s = grid.interp(*_series(odom[name]))
        pp[:, i], pv[:, i] = s[:, 0:2], s[:, 3:5]
    acc = np.zeros((len(grid.ns), 3))
    if cmds:
        tc, values = _series(cmds)
        acc = grid.hold(tc, values)
        if cmd_type == TWIST:
            acc = _twist_accel(acc, grid.hold(t, drone[:, 6:7])[:, 0], d[:, 3:6], dt)
        acc[grid.ns + _ON_GRID_NS < tc[0]] = 0.0  # no command yet
    elif say is not None:
        say(f"{path}: no command topic ({', '.join(COMMAND_TOPICS)}; --cmd-topic names another): "
            "the accelerations are 0")  # fmt: skip
    bits = grid.hold(*_series(contact))[:, 0].astype(np.int8) if contact else None
    outcome = Outcome[info["outcome"]] if info else Outcome.TIMEOUT
    controller = info["controller"] if info else f"bag:{path.name}"
    return Episode(env, controller, outcome, d[:, :3], d[:, 3:6], acc, pp, pv,
                   np.zeros(len(grid.ns), dtype=np.int8) if bits is None else bits,
                   seed=info.get("seed") if info else None, dt=dt)  # fmt: skip
