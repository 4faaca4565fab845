"""A test node: prints every command and status line it receives and publishes the pause topic
on request.

stdout lines: ``cmd <wall time> <vx> <vy> <vz>`` for each ``/cmd_vel`` Twist, ``status <wall
time> <text>`` for each ``/nasfm/status`` line, ``ready`` once subscribed. stdin lines:
``pause 1`` / ``pause 0`` publish ``std_msgs/Bool`` on ``/nasfm/pause``.
"""

from __future__ import annotations

import sys
import threading
import time

from nasfm.deploy.ros import Bool, String, Twist, rospy

_OUT = threading.Lock()


def _say(line: str) -> None:
    """One whole line to stdout: rospy runs each subscriber's callbacks on a thread of its own,
    and ``print`` writes a line and its end separately, so two callbacks' lines could mix."""
    with _OUT:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def main() -> None:
    rospy.init_node("nasfm_probe", disable_signals=True)
    pause = rospy.Publisher("/nasfm/pause", Bool, queue_size=1, latch=True)

    def on_cmd(msg) -> None:
        v = msg.linear
        _say(f"cmd {time.time():.6f} {v.x!r} {v.y!r} {v.z!r}")

    def on_status(msg) -> None:
        _say(f"status {time.time():.6f} {msg.data}")

    rospy.Subscriber("/cmd_vel", Twist, on_cmd, queue_size=100, tcp_nodelay=True)
    rospy.Subscriber("/nasfm/status", String, on_status, queue_size=100)
    _say("ready")
    for line in sys.stdin:
        word, _, value = line.strip().partition(" ")
        if word == "pause":
            pause.publish(Bool(data=value == "1"))
            _say(f"paused {time.time():.6f} {value}")


if __name__ == "__main__":
    main()
