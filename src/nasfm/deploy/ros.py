"""The ROS 1 edge: rospy, the message types, their conversions (:mod:`.rosmsg`'s, bound to
ROS 1's classes) and the nodes' parameters (:mod:`.node_params`' table, read as private
parameters).

ROS 1 comes from Debian's packages (``ros-core python3-rospy python3-nav-msgs
python3-geometry-msgs python3-visualization-msgs``), installed into the system Python's
``/usr/lib/python3/dist-packages``. The project's virtual environment does not see that folder,
so this module **appends** it to ``sys.path`` (after every entry of the environment, so the
environment's numpy and yaml win) before ``import rospy``. Only the ROS modules
(:mod:`.ros_controller`, :mod:`.ros_sim`, :mod:`nasfm.bench.ros`) import this one; the base
package never needs ROS. Set ``NASFM_ROS_PYTHONPATH`` to use another folder.

ROS 2's wheels (the ``ros2`` extra) install message packages under the same names
(``std_msgs``, ``nav_msgs``, ...) into the environment; this module loads every ``*_msgs``
package from the Debian folder first, and refuses to load in a process where ROS 2 is loaded.

Frames and units: :mod:`.rosmsg` (REP 103 / 105).
"""

from __future__ import annotations

import functools
import importlib.abc
import importlib.machinery
import os
import sys
from collections.abc import Iterable

from . import rosmsg
from .node_params import MISSING, NodeParam, Resolved, resolve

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
    "MSG",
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
    "params",
    "read_odometry",
    "rospy",
    "stamp_of",
    "twist_msg",
]


def stamp_of(msg) -> float:
    """The header stamp of a message, s."""
    return msg.header.stamp.to_sec()


#: ROS 1's message classes and times, for :mod:`.rosmsg`'s conversions.
MSG = rosmsg.Messages(Odometry, Twist, AccelStamped, Vector3, Point, ColorRGBA, Marker,
                      MarkerArray, rospy.Time.from_sec, lambda stamp: stamp.to_sec())  # fmt: skip
odometry_msg = functools.partial(rosmsg.odometry_msg, MSG)
read_odometry = functools.partial(rosmsg.read_odometry, MSG)
twist_msg = functools.partial(rosmsg.twist_msg, MSG)
accel_msg = functools.partial(rosmsg.accel_msg, MSG)
env_markers = functools.partial(rosmsg.env_markers, MSG)
live_markers = functools.partial(rosmsg.live_markers, MSG)
orientation_of = rosmsg.orientation_of


def params(table: Iterable[NodeParam]) -> Resolved:
    """A node's private parameters (``_name:=value`` on the command line, or the parameter
    server's ``~name``), each checked against its row of ``table``.

    Raises:
        ValueError: a value of the wrong type, out of range or not a choice (one line).
    """
    return resolve(
        table,
        lambda name: rospy.get_param(f"~{name}") if rospy.has_param(f"~{name}") else MISSING,
        f" of {rospy.get_name()}",
    )
