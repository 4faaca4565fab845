"""Speed of the ROS 2 controller node end to end, over DDS confined to the loopback.

:func:`bench_ros2` starts ``nasfm ros2 controller`` (``mode: acceleration``, whose
``AccelStamped`` carries the stamp of the odometry it answers; real time, ``sync: false``) in a
DDS domain of its own with discovery on localhost only, publishes the people's and the drone's
odometry from this process at ``rate`` Hz stamped with the wall clock, and measures for every
command the latency from the odometry's stamp to the command's arrival here, and the rate of
commands it sustains: the figures of ``nasfm ros bench`` for ROS 1 (:mod:`nasfm.bench.ros`,
:func:`~nasfm.bench.ros.latency_figures`). Run it with ``nasfm ros2 bench --models DIR --env
ENV.yaml``; it prints figures and asserts nothing.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..deploy.rosmsg import odometry_msg
from ..sim.state import from_specs
from ..world.spec import load_env
from .ros import latency_figures

__all__ = ["bench_ros2", "dds_environment"]

#: The node's parameters while it is timed: acceleration setpoints (stamped with their input),
#: real time, stale only after 0.5 s (a slow start is not a hover), few live markers.
NODE_ARGS = ("mode:=acceleration", "sync:=false", "max_age:=0.5", "marker_rate:=10")
#: s, the longest the node may take to start and subscribe (its kernels load on first use).
START_TIMEOUT = 90.0


def dds_environment(domain: int, home: Path) -> dict[str, str]:
    """The variables that put a ROS 2 node in DDS domain ``domain`` with discovery on
    localhost only (nothing leaves the machine), its logs under ``home``."""
    return {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log")}  # fmt: skip


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _measure(env_file: Path, domain: int, rate: float, seconds: float, node: subprocess.Popen,
             log: Path) -> dict[str, Any]:  # fmt: skip
    """In this process (an rclpy node of its own context): publish odometry at ``rate``,
    time the answers."""
    from ..deploy import ros2  # rclpy: the ros2 extra, optional

    world = from_specs([load_env(env_file)])
    context = ros2.rclpy.Context()
    ros2.rclpy.init(context=context, domain_id=domain)
    bench = ros2.Node("nasfm_bench", context=context)
    topics = ["/companion/odom"] + [f"/bot{i}/odom" for i in range(1, world.people_pos.shape[1])]
    people = [bench.create_publisher(ros2.Odometry, t, ros2.SENSOR) for t in topics]
    drone = bench.create_publisher(ros2.Odometry, "/drone/odom", ros2.SENSOR)
    got: list[tuple[float, float]] = []
    deep = ros2.QoSProfile(depth=1000, reliability=ros2.COMMAND.reliability)
    bench.create_subscription(ros2.AccelStamped, "/cmd_accel", lambda m: got.append(
        (time.time(), ros2.seconds(m.header.stamp))), deep)  # fmt: skip
    executor = ros2.SingleThreadedExecutor(context=context)
    executor.add_node(bench)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        end = time.monotonic() + START_TIMEOUT
        while drone.get_subscription_count() == 0:
            if node.poll() is not None:
                raise ValueError(f"{log}: nasfm ros2 controller exited ({node.returncode})")
            if time.monotonic() > end:
                raise ValueError(f"{log}: nasfm ros2 controller did not subscribe in "
                                 f"{START_TIMEOUT:g} s")  # fmt: skip
            time.sleep(0.05)
        time.sleep(1.0)  # the other subscriptions and the command's publisher
        period, sent, stamps = 1.0 / rate, 0, set()
        start = time.monotonic()
        while time.monotonic() - start < seconds + 1.0:  # (+1 s: the first tenth, left out)
            stamp = time.time()
            for i, pub in enumerate(people):
                pos = (*world.people_pos[0, i], 0.0)
                pub.publish(odometry_msg(ros2.MSG, stamp, pos, (0.5, 0.0, 0.0), "world",
                                         f"person{i}"))  # fmt: skip
            msg = odometry_msg(ros2.MSG, stamp, world.drone_pos[0], (0.0, 0.0, 0.0), "world",
                               "drone")  # fmt: skip
            stamps.add(ros2.seconds(msg.header.stamp))
            drone.publish(msg)
            sent += 1
            time.sleep(max(start + sent * period - time.monotonic(), 0.0))
        time.sleep(0.5)
    finally:
        executor.shutdown(timeout_sec=2.0)
        bench.destroy_node()
        ros2.rclpy.try_shutdown(context=context)
    return {**latency_figures(got, rate, stamps), "sent": sent}


def bench_ros2(models: Path, env_file: Path, rate: float = 200.0, seconds: float = 10.0,
               policy: str | None = None, domain: int | None = None,
               home: Path | None = None) -> dict[str, Any]:  # fmt: skip
    """Latency odometry -> command and the sustained rate of the ROS 2 controller node.

    Args:
        models, env_file: the node's ``--models`` and ``--env``.
        rate: Hz, odometry published (every input at once, the drone's last).
        seconds: measured time (1 s more is flown first and left out).
        policy: the node's ``policy`` parameter (default: the environment type's stage's).
        domain: the DDS domain (default: one of this process, 10 + pid % 90).
        home: ``ROS_HOME`` of both (default: a folder of this process under ``TMPDIR``).

    Raises:
        ValueError: the node did not start (one line; its log is in ``home``).
    """
    domain = 10 + os.getpid() % 90 if domain is None else domain
    home = home or Path(os.environ.get("TMPDIR", "/tmp")) / f"nasfm-bench-ros2-{os.getpid()}"
    home.mkdir(parents=True, exist_ok=True)
    keys = dds_environment(domain, home)
    os.environ.update(keys)  # (this process's rclpy reads them at init too)
    os.environ.pop("ROS_STATIC_PEERS", None)
    args = [*NODE_ARGS, *([f"policy:={policy}"] if policy else [])]
    cmd = [sys.executable, "-c", "from nasfm.cli import main; main()", "ros2", "controller",
           "--models", str(models), "--env", str(env_file), "--ros-args",
           *(w for a in args for w in ("-p", a))]  # fmt: skip
    log = home / "controller.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=dict(os.environ), stdout=out, stderr=subprocess.STDOUT)
        try:
            return _measure(env_file, domain, rate, seconds, proc, log)
        finally:
            with contextlib.suppress(OSError):
                _stop(proc)
