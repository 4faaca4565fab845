"""This project's simulator as a ROS 1 node (software in the loop): ``nasfm ros sim ENV.yaml``.

Publishes ``nav_msgs/Odometry`` of the drone, the companion and every bot (world frame, z up;
the people first, then the drone, all with the frame's stamp), applies the commands it receives
(``geometry_msgs/Twist`` velocity setpoints in the body frame, turned into the acceleration
``(R v_sp - v) / dt``, or ``geometry_msgs/AccelStamped`` in the world frame), steps
:func:`nasfm.sim.engine.step`, records the episode in the usual Parquet format
(:mod:`nasfm.episodes.store`) and prints its summary as one JSON line when the episode ends.

Under realistic :class:`~nasfm.sim.conditions.Conditions` (``nasfm ros sim ENV.yaml --flight
quadrotor+mocap``, or the file's ``flight:`` block) the drone is the named flight model in the
named wind, the odometry published is what the sensing model measures (the episode records
the truth), and each command reaches the drone ``latency`` control steps late.

``~lockstep: true`` (default): after publishing frame ``t`` the node waits for the command that
answers it (an AccelStamped with the frame's stamp, or the first Twist after publishing) for at
most ``~command_timeout`` s (then zero acceleration), so an episode over ROS is the same as
``nasfm simulate`` with the same controller, whatever the machine's load. ``~lockstep: false``:
the node runs in real time at ``~rate`` Hz with the latest command.

Parameters (``_name:=value``, or the parameter server; the topics are parameters too): the
table :data:`~nasfm.deploy.node_params.SIM_PARAMS`, printed by ``nasfm ros sim --help`` with
each default and range. At start the node logs one block: its timing (lockstep or real
time), the environment, the conditions flown, its topics, rates and frames, and the
parameters that came from the parameter server rather than the defaults. The episode itself
is :class:`~nasfm.deploy.node_logic.SimLoop`'s (the same for ROS 2's node).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..episodes.store import save_episode
from ..sim.conditions import IDEAL, Conditions, env_conditions
from ..world.spec import load_env
from . import ros, rosmsg
from .node_logic import SimLoop, sim_rows
from .node_params import SIM_PARAMS, Resolved, startup_lines
from .ros import rospy

__all__ = ["SimNode", "main"]


class SimNode:
    """The ROS 1 wiring of a :class:`~nasfm.deploy.node_logic.SimLoop` (see the module
    docstring)."""

    def __init__(self, loop: SimLoop, p: Resolved) -> None:
        self.loop = loop
        self.frame = p["frame_id"]
        topics = [p.topic("companion_odom")]
        topics += [p.topic("bot_odom", i=i) for i in range(1, loop.people)]
        self.people_pubs = [rospy.Publisher(t, ros.Odometry, queue_size=10, tcp_nodelay=True)
                            for t in topics]  # fmt: skip
        self.drone_pub = rospy.Publisher(p["drone_odom"], ros.Odometry, queue_size=10,
                                         tcp_nodelay=True)  # fmt: skip
        self.subs = [
            rospy.Subscriber(p["cmd_vel"], ros.Twist, self._twist, queue_size=10,
                             tcp_nodelay=True),
            rospy.Subscriber(p["cmd_accel"], ros.AccelStamped, self._accel, queue_size=10,
                             tcp_nodelay=True),
        ]  # fmt: skip

    def _twist(self, msg) -> None:
        self.loop.offer_twist(rosmsg.read_twist(msg))

    def _accel(self, msg) -> None:
        self.loop.offer_accel(*rosmsg.read_accel(ros.MSG, msg))

    def wait_for_controller(self, timeout: float) -> bool:
        """Wait until every odometry topic has a subscriber and a command topic a publisher."""
        end = time.monotonic() + timeout
        while not rospy.is_shutdown() and time.monotonic() < end:
            pubs = [self.drone_pub, *self.people_pubs]
            if all(p.get_num_connections() > 0 for p in pubs) and any(
                s.get_num_connections() > 0 for s in self.subs
            ):
                return True
            time.sleep(0.05)
        rospy.logwarn("nasfm sim: no controller connected after %.1f s", timeout)
        return False

    def publish(self, stamp: float) -> None:
        """The frame's odometry (the people first, then the drone), stamped ``stamp`` s."""
        *people, drone = self.loop.odometry()
        for pub, (pos, vel, child) in zip(self.people_pubs, people, strict=True):
            pub.publish(ros.odometry_msg(stamp, pos, vel, self.frame, child))
        self.drone_pub.publish(ros.odometry_msg(stamp, *drone[:2], self.frame, drone[2]))


def main(env_file: Path, out: Path | None, args: list[str], conditions: Conditions = IDEAL,
         flown: str = "") -> None:  # fmt: skip
    """Start the node, fly the episode, save it (``out``) and print its summary (JSON).

    ``conditions``: the command line's, resolved over the file's ``flight:`` block (``flown``
    says where each part came from).

    Raises:
        ValueError: a bad environment file or parameter (one line).
    """
    env = load_env(env_file)
    conditions = env_conditions(env, conditions)
    rospy.init_node("nasfm_sim", argv=["nasfm", *args], disable_signals=False)
    p = ros.params(SIM_PARAMS)
    loop = SimLoop(env, conditions, p)
    node = SimNode(loop, p)
    block = startup_lines("nasfm sim (ROS 1) runs:", sim_rows(loop, p, env_file, flown), p,
                          "the parameter server")  # fmt: skip
    rospy.loginfo("\n".join(block))
    node.wait_for_controller(p["start_timeout"])
    time.sleep(p["start_delay"])  # let the last connections settle
    episode = loop.run(node.publish, rospy.get_time(), p["controller_name"], rospy.is_shutdown)
    if out is not None:
        save_episode(episode, out)
    print(json.dumps(loop.summary(episode, out)), flush=True)
    rospy.signal_shutdown("episode done")
