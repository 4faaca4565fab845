"""A test node: prints every command and status line it receives and publishes the pause topic
on request.

stdout lines: ``cmd <wall time> <vx> <vy> <vz>`` for each ``/cmd_vel`` Twist, ``status <wall
time> <text>`` for each ``/nasfm/status`` line, ``ready`` once subscribed. stdin lines:
``pause 1`` / ``pause 0`` publish ``std_msgs/Bool`` on ``/nasfm/pause``.
"""

from __future__ import annotations

import sys
import time

from nasfm.deploy.ros import Bool, String, Twist, rospy


def main() -> None:
    rospy.init_node("nasfm_probe", disable_signals=True)
    pause = rospy.Publisher("/nasfm/pause", Bool, queue_size=1, latch=True)

    def on_cmd(msg) -> None:
        v = msg.linear
        print(f"cmd {time.time():.6f} {v.x!r} {v.y!r} {v.z!r}", flush=True)

    def on_status(msg) -> None:
        print(f"status {time.time():.6f} {msg.data}", flush=True)

    rospy.Subscriber("/cmd_vel", Twist, on_cmd, queue_size=100, tcp_nodelay=True)
    rospy.Subscriber("/nasfm/status", String, on_status, queue_size=100)
    print("ready", flush=True)
    for line in sys.stdin:
        word, _, value = line.strip().partition(" ")
        if word == "pause":
            pause.publish(Bool(data=value == "1"))
            print(f"paused {time.time():.6f} {value}", flush=True)


if __name__ == "__main__":
    main()
