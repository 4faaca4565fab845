"""The ROS nodes' parameters and topics, one table for ROS 1 and ROS 2, and the start-up summary.

Transport-free (no ROS import): the ROS 1 nodes read these parameters as private parameters
(``_name:=value``, or the parameter server) and these topics as parameters too; the ROS 2
nodes declare the parameters with descriptors (their description and range) and publish and
subscribe the topics by these names (remapped the ROS 2 way, ``-r /drone/odom:=/mocap/drone``);
the command line's ``--help`` prints :func:`help_text` of the same table.

:func:`resolve` reads a table through a transport's lookup, checks every value given (type,
range, choices: one line naming the parameter on failure) and remembers which were given
(:class:`Resolved`); :func:`startup_lines` is the block a node logs before it runs: its
timing (lockstep or real time), models, rates, frames and the parameters that did not come
from the defaults.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from ..config import CONTROL_RATE
from .chain import CoreParams
from .sensed import SensedParams

__all__ = [
    "BOTH_PARAMS",
    "CONTROLLER_PARAMS",
    "HOVER_WITHIN",
    "MISSING",
    "SIM_PARAMS",
    "NodeParam",
    "Resolved",
    "help_text",
    "resolve",
    "show_value",
    "startup_lines",
]

#: s, the longest a controller node may take to hover after its input stops (issue 31's
#: target); a node says so at start when ``max_age`` + the watchdog period exceed it.
HOVER_WITHIN = 0.1
#: What a lookup returns for a parameter nobody set.
MISSING: Any = object()

Value = bool | int | float | str


@dataclasses.dataclass(frozen=True)
class NodeParam:
    """One parameter of a node (its type is its default's).

    Attributes:
        name: as ROS spells it (``max_age``).
        default: the value when nobody sets it.
        help: one short line (units first).
        low, high: the range of a number (inclusive; None: unbounded).
        choices: the values a text parameter may take (empty: any).
        topic: the message type when the entry names a topic (its default is the topic).
    """

    name: str
    default: Value
    help: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    topic: str = ""

    @property
    def range_text(self) -> str:
        """``[0.001, 10]``, ``velocity|acceleration``, ``true|false`` or ``-``."""
        if self.choices:
            return "|".join(self.choices)
        if isinstance(self.default, bool):
            return "true|false"
        if self.low is not None or self.high is not None:
            lo = "-inf" if self.low is None else show_value(type(self.default)(self.low))
            hi = "inf" if self.high is None else show_value(type(self.default)(self.high))
            return f"[{lo}, {hi}]"
        return "-"

    def check(self, value: Any, where: str = "") -> Value:
        """``value`` as this parameter's type, or ValueError (one line naming it)."""
        name = f"parameter {self.name}{where}"
        kind = type(self.default)
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{name}: {value!r} is not true or false")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f"{name}: {value!r} is not text")
            if self.choices and value not in self.choices:
                raise ValueError(f"{name}: {value!r} is not one of {', '.join(self.choices)}")
            return value
        number = _number(value, kind is int)
        if number is None:
            raise ValueError(
                f"{name}: {value!r} is not {'an integer' if kind is int else 'a number'}"
            )
        if (self.low is not None and number < self.low) or (
            self.high is not None and number > self.high
        ):
            raise ValueError(f"{name}: {value!r} is outside {self.range_text}")
        return number


def _number(value: Any, integer: bool) -> int | float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if not math.isfinite(value):
        return None
    if integer:
        return int(value) if float(value).is_integer() else None
    return float(value)


def _topic(name: str, default: str, type_: str, help: str) -> NodeParam:
    return NodeParam(name, default, help, topic=type_)


_CORE = CoreParams()
_SENSED = SensedParams()
ODOMETRY = "nav_msgs/Odometry"
#: The topics both nodes share (the simulator publishes what the controller reads).
SHARED_TOPICS = (
    _topic("drone_odom", "/drone/odom", ODOMETRY, "the drone's odometry"),
    _topic("companion_odom", "/companion/odom", ODOMETRY, "the companion's odometry"),
    _topic("bot_odom", "/bot{i}/odom", ODOMETRY, "bot i = 1.. ({i} replaced)"),
    _topic("cmd_vel", "/cmd_vel", "geometry_msgs/Twist", "velocity setpoint, body frame"),
    _topic("cmd_accel", "/cmd_accel", "geometry_msgs/AccelStamped", "acceleration, world frame"),
    _topic("points", "/nasfm/points", "sensor_msgs/PointCloud2", "range returns, body frame"),
    _topic("detections", "/nasfm/people", "geometry_msgs/PoseArray", "people detected, world"),
)
_FRAME = NodeParam("frame_id", _CORE.frame or "world", "the frame of every odometry")

CONTROLLER_PARAMS: tuple[NodeParam, ...] = (
    *SHARED_TOPICS,
    _topic("markers", "/nasfm/markers", "visualization_msgs/MarkerArray",
           "prediction, command; /static"),
    _topic("pause", "/nasfm/pause", "std_msgs/Bool", "true: hover until false"),
    _topic("status", "/nasfm/status", "std_msgs/String", "why it hovers, once per cause"),
    NodeParam("mode", "velocity", "Twist or AccelStamped command",
              choices=("velocity", "acceleration")),
    _FRAME,
    NodeParam("max_age", _CORE.max_age, "s, older input: hover",
              1e-3, 10.0),
    NodeParam("watchdog_rate", 100.0, "Hz, lost-input checks", 1.0, 1000.0),
    NodeParam("marker_rate", 10.0, "Hz, live markers at most", 0.1, 100.0),
    NodeParam("rate", CONTROL_RATE, "Hz, rate the velocity setpoint assumes", 1.0, 1000.0),
    NodeParam("sync", False, "answer when all inputs share a stamp"),
    NodeParam("format", "onnx", "model files", choices=("onnx", "npz")),
    NodeParam("policy", "", "name or stem (default: env's stage)"),
    NodeParam("predictor", "", "name (cv: constant velocity)"),
    NodeParam("collision", "", "name (off: none)"),
    NodeParam("area", _CORE.area, "brake at bounds; outside, fly back"),
    NodeParam("safety", _CORE.safety, "add the braking safety filter"),
    _topic("scan", "/scan", "sensor_msgs/LaserScan", "range returns, body frame"),
    NodeParam("obstacles", "map", "env file's, or sensed (points, scan)",
              choices=("map", "points", "scan")),
    NodeParam("people", "odometry", "bots by odometry or detections",
              choices=("odometry", "detections")),
    NodeParam("body_frame", _SENSED.body_frame, "the frame of the range returns"),
    NodeParam("scan_max_age", _SENSED.scan_max_age, "s, older returns: hover", 1e-3, 10.0),
    NodeParam("people_max_age", _SENSED.people_max_age, "s, older detections: hover",
              1e-3, 10.0),
)  # fmt: skip

SIM_PARAMS: tuple[NodeParam, ...] = (
    *SHARED_TOPICS,
    _FRAME,
    NodeParam("lockstep", True, "wait for each frame's command"),
    NodeParam("rate", CONTROL_RATE, "Hz, frame rate in real time", 1.0, 1000.0),
    NodeParam("command_timeout", 1.0, "s, lockstep wait, then zero accel", 0.01, 60.0),
    NodeParam("max_steps", 0, "frames (0: the env's time limit)", 0, 10**7),
    NodeParam("start_timeout", 60.0, "s to wait for a controller", 0.0, 3600.0),
    NodeParam("start_delay", 0.5, "s more, for the last connections", 0.0, 60.0),
    NodeParam("controller_name", "ros", "the episode's controller name"),
    NodeParam("sensed", False, "publish range returns and detections"),
)


def _same(name: str) -> str:
    return name


#: Both nodes' parameters (``nasfm ros2 run``: a name in both reaches both), each name once.
BOTH_PARAMS: tuple[NodeParam, ...] = tuple(
    {p.name: p for p in (*SIM_PARAMS, *CONTROLLER_PARAMS)}.values()
)


@dataclasses.dataclass(frozen=True)
class Resolved:
    """A node's parameter values (every one of its table) and which were given.

    Attributes:
        values: name -> value (checked); a topic's entry holds the name the node creates its
            publisher or subscription with.
        given: the names set by the transport (parameter server, ``--ros-args``; a remapped
            topic), in table order.
        topics: the names of the entries that are topics.
        rename: a topic's name -> the name it is used under (ROS 2's remapping; ROS 1 reads
            topics as parameters: the same).
    """

    values: dict[str, Value]
    given: tuple[str, ...]
    topics: tuple[str, ...] = ()
    rename: Callable[[str], str] = _same

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def topic(self, name: str, **fmt: Any) -> str:
        """The topic entry ``name`` names, ``{i}`` replaced from ``fmt``."""
        return str(self.values[name]).format(**fmt)

    def shown(self, name: str, **fmt: Any) -> str:
        """The topic as the graph sees it (remapped), for the logs."""
        return self.rename(self.topic(name, **fmt))


def resolve(
    table: Iterable[NodeParam],
    lookup: Callable[[str], Any],
    where: str = "",
    rename: Callable[[str], str] = _same,
) -> Resolved:
    """Every parameter of ``table`` through ``lookup`` (``name -> value``, or :data:`MISSING`
    when not set), each checked; ``rename``: how the transport remaps a topic (a topic whose
    name it changes counts as given).

    Raises:
        ValueError: a value of the wrong type, out of range or not a choice (one line).
    """
    values, given, topics = {}, [], []
    for p in table:
        raw = lookup(p.name)
        if raw is MISSING:
            values[p.name] = p.default
        else:
            values[p.name] = p.check(raw, where)
            given.append(p.name)
        if p.topic:
            topics.append(p.name)
            name = str(values[p.name])
            if p.name not in given and "{" not in name and rename(name) != name:
                given.append(p.name)  # remapped
    return Resolved(values, tuple(given), tuple(topics), rename)


def show_value(value: Value) -> str:
    """A value as ROS spells it (``true``, ``0.08``, ``""``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value) if value != "" else '""'


def help_text(table: Sequence[NodeParam], ros: int) -> str:
    """The parameters and topics of ``table`` for ``--help`` (``ros``: 1 or 2, how to set
    them)."""
    params = [p for p in table if not p.topic]
    topics = [p for p in table if p.topic]
    how = "_name:=value" if ros == 1 else "--ros-args -p name:=value"
    row = "{:<16}{:<9} {:<13} {}"
    lines = [f"Parameters ({how}):", "", row.format("name", "default", "range", "meaning")]
    lines += [row.format(p.name, show_value(p.default), p.range_text, p.help) for p in params]
    remap = "_name:=/topic" if ros == 1 else "--ros-args -r /default:=/topic"
    lines += ["", f"Topics ({remap}):", ""]
    row = "{:<16}{:<16} {:<13} {}"
    lines += [row.format("name", "default", "type", "meaning")]
    lines += [row.format(p.name, p.default, p.topic.split("/")[-1], p.help) for p in topics]
    return "\n".join(lines)


def startup_lines(
    title: str, rows: Sequence[tuple[str, str]], resolved: Resolved, source: str
) -> list[str]:
    """The block a node logs before it runs: ``title``, one line per ``(key, text)`` row, and
    the parameters that came from ``source`` (the parameter server, ``--ros-args``) rather
    than the defaults."""
    rows = [*rows, ("set", _given(resolved, source))]
    width = max(len(k) for k, _ in rows)
    return [title, *(f"  {k:<{width}}  {v}" for k, v in rows)]


def _given(resolved: Resolved, source: str) -> str:
    if not resolved.given:
        return f"nothing from {source}: every parameter is its default"
    shown = ", ".join(
        f"{n}={resolved.shown(n) if n in resolved.topics else show_value(resolved.values[n])}"
        for n in resolved.given
    )
    return f"{shown} (from {source}; the rest are defaults)"
