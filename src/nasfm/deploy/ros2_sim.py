"""This project's simulator as a ROS 2 node (software in the loop): ``nasfm ros2 sim ENV.yaml``,
and the controller and the simulator in one command: ``nasfm ros2 run ENV.yaml --models M``.

The contract of ROS 1's node (:mod:`.ros_sim`; the episode is :class:`~nasfm.deploy.
node_logic.SimLoop`'s for both): publishes ``nav_msgs/Odometry`` of every person, then of the
drone, all with the frame's stamp, in the world frame (``frame_id``; REP 103: x, y on the
ground, z up; children ``person<i>`` and ``drone`` aligned with the world: yaw 0, so their
twists are in the world's axes too, REP 105); applies ``geometry_msgs/Twist`` velocity setpoints
(body frame = world: the simulated drone keeps yaw 0) and ``geometry_msgs/AccelStamped``
accelerations (world frame); steps, records the episode (Parquet) and prints its summary as
one JSON line. ``lockstep: true`` (default) waits for the command that answers each frame, so
the episode is ``nasfm simulate``'s with the same controller; ``false``: real time at ``rate``.

Parameters: :data:`~nasfm.deploy.node_params.SIM_PARAMS` less its topics (declared with
descriptors; ``--ros-args -p name:=value``); topics by their default names, remapped the ROS 2
way. QoS: :mod:`.ros2` (odometry out reliable, commands reliable). ``nasfm ros2 run`` starts
both nodes (``nasfm_controller``, ``nasfm_sim``) in one process on one executor: their messages
still go through DDS, each node declares its own parameters, and ``-p name:=value`` reaches
both (``rate``, ``frame_id``). Beside a simulator in lockstep the controller's ``sync`` and
``max_age`` default to lockstep's (:func:`lockstep_defaults`; said in its start-up block).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

from ..episodes.store import save_episode
from ..sim.conditions import IDEAL, Conditions, env_conditions
from ..sim.episode import Episode
from ..world.spec import EnvSpec, load_env
from . import ros2, ros2_controller
from .node_logic import SimLoop, sim_rows
from .node_params import CONTROLLER_PARAMS, SIM_PARAMS, Resolved, startup_lines
from .rosmsg import cloud_msg, odometry_msg, poses_msg, read_accel, read_twist

__all__ = ["SimNode", "lockstep_defaults", "main", "run"]

_M = ros2.MSG
MAX_AGE = next(p for p in CONTROLLER_PARAMS if p.name == "max_age")


class SimNode:
    """The ROS 2 wiring of a :class:`~nasfm.deploy.node_logic.SimLoop` on ``node``."""

    def __init__(self, node: ros2.Node, loop: SimLoop, p: Resolved) -> None:
        self.node, self.loop, self.p = node, loop, p
        self.frame = p["frame_id"]
        topics = [p.topic("companion_odom")]
        topics += [p.topic("bot_odom", i=i) for i in range(1, loop.people)]
        self.people_pubs = [node.create_publisher(ros2.Odometry, t, ros2.LOCKSTEP) for t in topics]
        self.drone_pub = node.create_publisher(ros2.Odometry, p["drone_odom"], ros2.LOCKSTEP)
        self.sensed_pubs = None
        if p["sensed"]:  # the range returns and the people detected, at their sensors' rates
            self.sensed_pubs = (
                node.create_publisher(ros2.PointCloud2, p["points"], ros2.LOCKSTEP),
                node.create_publisher(ros2.PoseArray, p["detections"], ros2.LOCKSTEP),
            )
        self.subs = [
            node.create_subscription(ros2.Twist, p["cmd_vel"],
                                     lambda m: loop.offer_twist(read_twist(m)), ros2.COMMAND),
            node.create_subscription(ros2.AccelStamped, p["cmd_accel"],
                                     lambda m: loop.offer_accel(*read_accel(_M, m)), ros2.COMMAND),
        ]  # fmt: skip

    def wait_for_controller(self, timeout: float) -> bool:
        """Wait until every odometry topic has a subscriber and a command topic a publisher."""
        end = time.monotonic() + timeout
        while ros2.rclpy.ok() and time.monotonic() < end:
            bots = all(p.get_subscription_count() > 0 for p in self.people_pubs[1:]) or (
                self.sensed_pubs is not None and self.sensed_pubs[1].get_subscription_count() > 0
            )  # (a controller on detections reads no bot's odometry)
            pubs = [self.drone_pub, self.people_pubs[0]]
            if (
                bots
                and all(p.get_subscription_count() > 0 for p in pubs)
                and any(s.get_publisher_count() > 0 for s in self.subs)
            ):
                return True
            time.sleep(0.05)
        self.node.get_logger().warning(f"no controller connected after {timeout:.1f} s")
        return False

    def publish(self, stamp: float) -> None:
        """The frame's odometry (the people first, then the drone), stamped ``stamp`` s."""
        *people, drone = self.loop.odometry()
        for pub, (pos, vel, child) in zip(self.people_pubs, people, strict=True):
            pub.publish(odometry_msg(_M, stamp, pos, vel, self.frame, child))
        if self.sensed_pubs is not None:  # (before the drone's odometry, which is answered)
            points, detected = self.loop.sensed()
            if points is not None:
                self.sensed_pubs[0].publish(cloud_msg(_M, stamp, drone[2], points))
            if detected is not None:
                self.sensed_pubs[1].publish(poses_msg(_M, stamp, self.frame, detected))
        self.drone_pub.publish(odometry_msg(_M, stamp, *drone[:2], self.frame, drone[2]))

    def fly(self) -> Episode:
        """Wait for the controller, then fly the episode (the executor spins elsewhere)."""
        p = self.p
        self.wait_for_controller(p["start_timeout"])
        time.sleep(p["start_delay"])  # let the last connections settle
        t0 = self.node.get_clock().now().nanoseconds * 1e-9
        return self.loop.run(self.publish, t0, p["controller_name"], lambda: not ros2.rclpy.ok())


def _sim(node: ros2.Node, env: EnvSpec, env_file: Path, conditions: Conditions,
         flown: str) -> SimNode:  # fmt: skip
    p = ros2.declare(node, SIM_PARAMS)
    loop = SimLoop(env, conditions, p)
    wiring = SimNode(node, loop, p)
    block = startup_lines("nasfm sim (ROS 2) runs:", sim_rows(loop, p, env_file, flown), p,
                          "--ros-args")  # fmt: skip
    node.get_logger().info("\n".join(block))
    return wiring


def _fly(nodes: list[ros2.Node], sim: SimNode, out: Path | None) -> None:
    """Spin ``nodes`` in a thread while ``sim`` flies; save the episode, print its summary."""
    executor = ros2.SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        episode = sim.fly()
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
    if out is not None:
        save_episode(episode, out)
    print(json.dumps(sim.loop.summary(episode, out)), flush=True)


def main(env_file: Path, out: Path | None, args: list[str], conditions: Conditions = IDEAL,
         flown: str = "") -> None:  # fmt: skip
    """Start the simulator node, fly the episode, save it (``out``), print its summary (JSON).

    Raises:
        ValueError: a bad environment file, parameter or argument (one line).
    """
    env = load_env(env_file)
    conditions = env_conditions(env, conditions)
    with ros2.session(args):
        node = ros2.Node("nasfm_sim")
        _fly([node], _sim(node, env, env_file, conditions, flown), out)


def run(models: Path, env_file: Path, out: Path | None, args: list[str],
        conditions: Conditions = IDEAL, flown: str = "") -> None:  # fmt: skip
    """The controller and the simulator nodes in this process (one executor, messages over
    DDS): fly the episode, save it, print its summary (JSON).

    Raises:
        ValueError: a bad environment file, model, parameter or argument (one line).
    """
    env = load_env(env_file)
    conditions = env_conditions(env, conditions)
    with ros2.session(args):
        sim_node = ros2.Node("nasfm_sim")
        sim = _sim(sim_node, env, env_file, conditions, flown)
        controller = ros2.Node("nasfm_controller")
        ros2_controller.start(controller, models, env, lockstep_defaults(sim.loop))
        _fly([controller, sim_node], sim, out)


def lockstep_defaults(loop: SimLoop) -> dict[str, object]:
    """The controller's defaults beside a simulator in lockstep: ``sync`` (answer a frame once
    every input has arrived) and a ``max_age`` that outlasts a frame's wait (a lockstep run is
    paced by the computation, not the wall clock: the wall-clock watchdog would otherwise
    answer a slow frame with a hover). Nothing in real time."""
    if not loop.lockstep:
        return {}
    return {"sync": True, "max_age": min(loop.timeout + 1.0, MAX_AGE.high)}
