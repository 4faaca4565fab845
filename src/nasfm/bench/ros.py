"""Speed of the deployed controller: the core in process, and the ROS node end to end.

:func:`bench_core` times :meth:`~nasfm.deploy.core.ControllerCore.command` (observations in,
command out) from ``.onnx`` and from ``.npz`` files. :func:`bench_ros` starts a roscore on a free
loopback port and the controller node (``~mode: acceleration``, whose ``AccelStamped`` carries
the stamp of the odometry it answers), publishes the people's and the drone's odometry from this
process at ``rate`` Hz stamped with the wall clock, and measures for every command the latency
from the odometry's stamp to the command's arrival, and the rate of commands it sustains. Run
it with ``nasfm ros bench --models DIR --env ENV.yaml``; it prints figures, asserts nothing.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..deploy.core import ControllerCore
from ..deploy.node_logic import node_models
from ..sim.state import from_specs
from ..world.spec import load_env

__all__ = ["bench_core", "bench_ros", "latency_figures", "roscore"]


def bench_core(
    models: Path,
    env_file: Path,
    frames: int = 600,
    policy: str | None = None,
    formats: tuple[str, ...] = ("onnx", "npz"),
) -> dict[str, Any]:
    """Median and 99th percentile of one ``command`` call, µs, per model format (``npz``
    needs the training stack; a vehicle's install times ``onnx`` alone)."""
    env = load_env(env_file)
    world = from_specs([env])
    out: dict[str, Any] = {}
    for fmt in formats:
        files = node_models(models, env, fmt, policy)  # the models the node would fly
        core = ControllerCore(env, files)
        times = []
        for k in range(frames):
            t = k * world.dt
            core.observe_drone(t, world.drone_pos[0], world.drone_vel[0])
            for i in range(core.people):
                core.observe_person(i, t, world.people_pos[0, i], world.people_vel[0, i])
            t0 = time.perf_counter()
            core.command(t)
            times.append(time.perf_counter() - t0)
        us = np.array(times[frames // 10 :]) * 1e6
        out[f"core_{fmt}_median_us"] = float(np.median(us))
        out[f"core_{fmt}_p99_us"] = float(np.percentile(us, 99))
    return out


@contextlib.contextmanager
def roscore(home: Path):
    """A roscore on a free loopback port; yields the environment variables that reach it."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_IP": "127.0.0.1",
           "ROS_HOME": str(home)}  # fmt: skip
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        yield env
    finally:
        _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def latency_figures(got: list[tuple[float, float]], rate: float,
                    sent: set[float]) -> dict[str, Any]:  # fmt: skip
    """Figures of ``(arrival s, stamp answered s)`` pairs (wall clock), the first tenth left
    out (warm-up): latency median and 99th percentile (ms) and the sustained rate (Hz, by the
    stamps answered). One answer per odometry stamp in ``sent``, its first: the watchdog's
    hovers carry the last stamp seen (after the last odometry, or after a gap longer than
    ``max_age`` on a loaded machine) and are counted apart, as ``hovers``."""
    answered: set[float] = set()
    answers = []
    for arrival, stamp in got:
        if stamp in sent and stamp not in answered:
            answered.add(stamp)
            answers.append((arrival, stamp))
    hovers, got = len(got) - len(answers), answers
    rows = np.array(got[len(got) // 10 :]) if got else np.zeros((0, 2))
    lat = (rows[:, 0] - rows[:, 1]) * 1e3
    span = rows[-1, 1] - rows[0, 1] if len(rows) > 1 else float("nan")
    return {
        "published_hz": rate,
        "commands": int(len(got)),
        "hovers": int(hovers),
        "latency_median_ms": float(np.median(lat)) if len(lat) else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        "sustained_hz": float((len(rows) - 1) / span) if len(rows) > 1 else 0.0,
    }


def _measure(env, rate: float, seconds: float) -> dict[str, Any]:
    """In this process (a rospy node): publish odometry at ``rate``, time the answers."""
    from ..deploy import ros  # rospy: ROS 1 from Debian, optional

    rospy = ros.rospy
    rospy.init_node("nasfm_bench", disable_signals=True)
    world = from_specs([env])
    P = world.people_pos.shape[1]
    topics = ["/companion/odom"] + [f"/bot{i}/odom" for i in range(1, P)]
    people = [rospy.Publisher(t, ros.Odometry, queue_size=1, tcp_nodelay=True) for t in topics]
    drone = rospy.Publisher("/drone/odom", ros.Odometry, queue_size=1, tcp_nodelay=True)
    got: list[tuple[float, float]] = []
    rospy.Subscriber("/cmd_accel", ros.AccelStamped,
                     lambda m: got.append((time.time(), ros.stamp_of(m))),
                     queue_size=1000, tcp_nodelay=True)  # fmt: skip
    end = time.monotonic() + 60.0
    while drone.get_num_connections() == 0 and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    period, sent, stamps = 1.0 / rate, 0, set()
    start = time.monotonic()
    while time.monotonic() - start < seconds + 1.0:
        stamp = time.time()
        for i, pub in enumerate(people):
            pos = (*world.people_pos[0, i], 0.0)
            pub.publish(ros.odometry_msg(stamp, pos, (0.5, 0.0, 0.0), "world", f"person{i}"))
        msg = ros.odometry_msg(stamp, world.drone_pos[0], (0, 0, 0), "world", "drone")
        stamps.add(ros.stamp_of(msg))
        drone.publish(msg)
        sent += 1
        time.sleep(max(start + sent * period - time.monotonic(), 0.0))
    time.sleep(0.5)
    return {**latency_figures(got, rate, stamps), "sent": sent}


def bench_ros(models: Path, env_file: Path, rate: float = 100.0, seconds: float = 10.0,
              home: Path | None = None, policy: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Latency odometry -> command and the sustained rate of the controller node over ROS."""
    home = home or Path(os.environ.get("TMPDIR", "/tmp")) / f"nasfm-bench-ros-{os.getpid()}"
    with roscore(home) as env:
        os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME")})
        cmd = [sys.executable, "-c", "from nasfm.cli import main; main()", "ros", "controller",
               "--models", str(models), "--env", str(env_file), "_mode:=acceleration",
               "_sync:=false", "_max_age:=0.5", "_marker_rate:=10"]  # fmt: skip
        if policy:
            cmd.append(f"_policy:={policy}")
        node = subprocess.Popen(cmd, env=env, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            return _measure(load_env(env_file), rate, seconds)
        finally:
            _stop(node)
