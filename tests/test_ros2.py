"""The ROS 2 nodes over real DDS, confined to the loopback (a domain of this run, localhost
discovery): the simulator in the loop flies as ``nasfm simulate`` does; pause, lost and NaN
odometry hover; parameters are declared, listed and checked.

ROS 2 (the ``ros2`` extra) is part of ``dev``: without it this file fails at import, it does
not skip.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import deploy_models
from nasfm.cli import app
from nasfm.deploy import ros2
from nasfm.deploy.node_params import CONTROLLER_PARAMS
from nasfm.deploy.onnx import export_folder
from nasfm.deploy.rosmsg import odometry_msg, read_twist
from nasfm.episodes.store import episode_summary, load_episode
from nasfm.learn.learned import parse_learned
from nasfm.sim.conditions import parse_conditions
from nasfm.sim.rollout import rollout
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate
from nasfm.world.spec import load_env, save_env

HERE = Path(__file__).parent
CLI = [sys.executable, "-c", "from nasfm.cli import main; main()"]
#: A DDS domain of this run (0..101 are the ones every platform's ports allow).
DOMAIN = 10 + os.getpid() % 90


@pytest.fixture(scope="module")
def dds(tmp_path_factory):
    """The environment of every node here: this run's domain, discovery on localhost only."""
    home = tmp_path_factory.mktemp("ros2")
    keys = {"ROS_DOMAIN_ID": str(DOMAIN), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log")}  # fmt: skip
    saved = {k: os.environ.get(k) for k in (*keys, "ROS_STATIC_PEERS")}
    os.environ.update(keys)
    os.environ.pop("ROS_STATIC_PEERS", None)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent / "src"), str(HERE)])}
    try:
        yield env
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Tiny models (npz + onnx) and short K and Lab environment files."""
    root = tmp_path_factory.mktemp("deploy2")
    models = deploy_models.train(root / "models")
    export_folder(models, models)
    envs = {}
    for kind, seconds in (("K", 4.0), ("Lab", 4.0), ("K-long", 120.0)):
        envs[kind] = root / f"{kind}.yaml"
        env = generate(kind.split("-")[0], 0, 0).model_copy(update={"time_limit": seconds})
        save_env(env, envs[kind])
    return {"models": models, "envs": envs}


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@contextlib.contextmanager
def _node(args, env, log: Path):
    with open(log, "w") as out:
        proc = subprocess.Popen([*CLI, *args], env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            _stop(proc)


def _reference(files, env_file, conditions):
    (ep,) = rollout([load_env(env_file)], parse_learned(str(files["models"])).build(),
                    conditions=conditions)  # fmt: skip
    return ep


def _check_flight(summary: dict, ep_file: Path, reference) -> None:
    assert summary["missed_commands"] == 0
    assert summary["frames"] == reference.frames == 121  # 4 s to the end at 30 Hz
    assert summary["outcome"] == episode_summary(reference)["outcome"]
    episode = load_episode(ep_file)
    assert np.abs(episode.drone_pos - reference.drone_pos).max() < 0.05  # m


def test_ros2_run_flies_an_environment_as_simulate_does(dds, files, tmp_path):
    """``nasfm ros2 run``: both nodes, lockstep, velocity setpoints (the default)."""
    env_file, ep_file = files["envs"]["K"], tmp_path / "ep.parquet"
    out = subprocess.run([*CLI, "ros2", "run", str(env_file), "--models", str(files["models"]),
                          "--out", str(ep_file)], env=dds, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    _check_flight(json.loads(out.stdout.strip().splitlines()[-1]), ep_file,
                  _reference(files, env_file, parse_conditions("ideal")))  # fmt: skip
    log = out.stderr
    # start-up: what each node runs, in one block
    assert "nasfm sim (ROS 2) runs:" in log and "nasfm controller (ROS 2) runs:" in log
    assert "timing       lockstep: each frame waits up to 1 s" in log
    assert "timing     lockstep (sync)" in log
    assert "policy-KL-mlp3.onnx" in log and "predictor-paths-mlp3.onnx" in log
    assert "detector   " in log and "collision-collision-mlp2.onnx" in log
    assert "defaults   sync=true, max_age=2 (beside the simulator in lockstep)" in log
    assert log.count("set          nothing from --ros-args: every parameter is its default") == 1


def test_the_two_nodes_fly_realistic_conditions_as_simulate_does(dds, files, tmp_path):
    """``nasfm ros2 controller`` and ``nasfm ros2 sim`` apart: acceleration commands, a
    quadrotor seen through mocap in gusts, parameters given on the command line."""
    env_file, ep_file = files["envs"]["Lab"], tmp_path / "ep.parquet"
    flight = "quadrotor+mocap+gusts"
    ctrl = [
        "ros2",
        "controller",
        "--models",
        str(files["models"]),
        "--env",
        str(env_file),
        "--ros-args",
        "-p",
        "mode:=acceleration",
        "-p",
        "sync:=true",
        "-p",
        "max_age:=5",
    ]
    sim = ["ros2", "sim", str(env_file), "--out", str(ep_file), "--flight", flight]  # fmt: skip
    with _node(ctrl, dds, tmp_path / "controller.log"):
        out = subprocess.run([*CLI, *sim], env=dds, capture_output=True, text=True, timeout=120)
    log = (tmp_path / "controller.log").read_text()
    assert out.returncode == 0, out.stdout + out.stderr + log
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    conditions = parse_conditions(flight)
    assert summary["conditions"] == conditions.label
    _check_flight(summary, ep_file, _reference(files, env_file, conditions))
    assert "mode=acceleration, max_age=5, sync=true (from --ros-args; the rest are defaults)" in log
    assert "command    acceleration: geometry_msgs/AccelStamped on /cmd_accel" in log


class _Probe:
    """A node in this process: publishes the drone's and the companion's odometry and the
    pause, records the commands (monotonic time of arrival, body velocity) and status lines."""

    def __init__(self) -> None:
        self.context = ros2.rclpy.Context()
        ros2.rclpy.init(context=self.context, domain_id=DOMAIN)
        self.node = ros2.Node("nasfm_probe", context=self.context)
        make = self.node.create_publisher
        self.drone = make(ros2.Odometry, "/drone/odom", ros2.SENSOR)
        self.companion = make(ros2.Odometry, "/companion/odom", ros2.SENSOR)
        self.pause = make(ros2.Bool, "/nasfm/pause", ros2.COMMAND)
        self.cmds: list[tuple[float, np.ndarray]] = []
        self.status: list[str] = []
        self.node.create_subscription(ros2.Twist, "/cmd_vel", self._cmd, ros2.COMMAND)
        self.node.create_subscription(
            ros2.String, "/nasfm/status", lambda m: self.status.append(m.data), ros2.LATCHED
        )
        self.executor = ros2.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _cmd(self, msg) -> None:
        self.cmds.append((time.monotonic(), read_twist(msg)))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        ros2.rclpy.try_shutdown(context=self.context)

    def send(self, drone_pos, companion_pos, seconds: float, rate: float = 30.0) -> float:
        """Publish both odometries at ``rate`` for ``seconds``; the time of the last (mono)."""
        last = time.monotonic()
        for _ in range(max(1, int(seconds * rate))):
            stamp = time.time()
            self.companion.publish(odometry_msg(ros2.MSG, stamp, (*companion_pos, 0.0),
                                                (0.5, 0.0, 0.0), "world", "person0"))  # fmt: skip
            self.drone.publish(odometry_msg(ros2.MSG, stamp, drone_pos, (0.0, 0.0, 0.0),
                                            "world", "drone"))  # fmt: skip
            last = time.monotonic()
            time.sleep(1.0 / rate)
        return last

    def after(self, t: float) -> list[tuple[float, np.ndarray]]:
        return [(s, v) for s, v in list(self.cmds) if s > t]

    def wait_for(self, condition, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            time.sleep(0.02)
        assert condition(), (self.cmds[-3:], self.status)


def test_pause_lost_and_nan_odometry_hover(dds, files, tmp_path):
    env_file = files["envs"]["K-long"]
    world = from_specs([load_env(env_file)])
    drone, person = world.drone_pos[0], world.people_pos[0, 0]
    ctrl = ["ros2", "controller", "--models", str(files["models"]), "--env", str(env_file)]
    probe = _Probe()
    try:
        with _node(ctrl, dds, tmp_path / "controller.log") as proc:
            probe.wait_for(lambda: probe.node.count_subscribers("/drone/odom") > 0
                           or proc.poll() is not None, 60)  # fmt: skip
            assert proc.poll() is None, (tmp_path / "controller.log").read_text()
            end = time.monotonic() + 60.0  # until it flies (its first frames load the kernels)
            while time.monotonic() < end and not (
                len(probe.cmds) >= 5 and all(np.abs(v).max() > 0 for _, v in probe.cmds[-5:])
            ):
                probe.send(drone, person, 0.2)
            t0 = time.monotonic()
            probe.send(drone, person, 0.5)
            flying = probe.after(t0)
            assert len(flying) >= 10 and all(np.abs(v).max() > 0 for _, v in flying)
            # pause: hover is published (the drone must not fly its last setpoint on)
            t_pause = time.monotonic()
            probe.pause.publish(ros2.Bool(data=True))
            probe.send(drone, person, 0.5)
            paused = probe.after(t_pause + 0.1)
            assert len(paused) >= 5 and all(not v.any() for _, v in paused)
            assert probe.after(t_pause)[0][0] - t_pause < 0.1
            t_resume = time.monotonic()
            probe.pause.publish(ros2.Bool(data=False))
            probe.send(drone, person, 0.5)
            assert any(np.abs(v).max() > 0 for _, v in probe.after(t_resume + 0.1))
            # a NaN in the odometry: hover, and a status line that says why
            t_nan = time.monotonic()
            probe.send((math.nan, drone[1], drone[2]), person, 0.2)
            nan = probe.after(t_nan)
            assert nan and all(not v.any() for _, v in nan)
            probe.wait_for(lambda: any("not finite" in s for s in probe.status))
            probe.send(drone, person, 0.3)
            # lost odometry: hover within 0.1 s of the last message, and hover only
            t_last = probe.send(drone, person, 0.3)
            time.sleep(1.0)
        assert any(np.abs(v).max() > 0 for _, v in probe.after(t_nan + 0.3))
        after = probe.after(t_last)
        hover = [t for t, v in after if not v.any()]
        assert hover and hover[0] - t_last <= 0.1, [(t - t_last, v) for t, v in after[:5]]
        assert all(not v.any() for t, v in after if t >= hover[0])
    finally:
        probe.close()
    said = probe.status
    assert "hover: paused" in said, said
    assert f"refused: drone: position (nan, {drone[1]:.4g}, {drone[2]:.4g}) is not finite" in said
    assert any(s.startswith("hover: lost: no ") for s in said), said
    assert "ok: commands from the controller again" in said, said


def _declared(overrides: dict, args: tuple[str, ...] = ()):
    """The controller's parameters declared on a node given ``overrides`` and ROS arguments
    ``args`` (in this process)."""
    context = ros2.rclpy.Context()
    ros2.rclpy.init(context=context, domain_id=DOMAIN)
    given = [ros2.Parameter(k, value=v) for k, v in overrides.items()]
    node = ros2.Node("nasfm_controller", context=context, parameter_overrides=given,
                     cli_args=list(args))  # fmt: skip
    try:
        p = ros2.declare(node, CONTROLLER_PARAMS)
        shown = (p.shown("cmd_vel"), p.shown("bot_odom", i=1))  # (remapped by the live node)
        return p, node.describe_parameters(["max_age"])[0], shown
    finally:
        node.destroy_node()
        ros2.rclpy.try_shutdown(context=context)


def test_parameters_are_declared_with_their_ranges_and_checked(dds, files):
    out = CliRunner().invoke(app, ["ros2", "controller", "--help"], env={"COLUMNS": "100"})
    assert out.exit_code == 0
    for p in CONTROLLER_PARAMS:  # every parameter with its default and range, and every topic
        assert p.name in out.output
    assert "max_age         0.08      [0.001, 10]   s, older input: hover" in out.output
    assert "mode            velocity  velocity|acceleration" in out.output
    assert "cmd_vel         /cmd_vel         Twist" in out.output
    p, descriptor, _ = _declared({"max_age": 1, "mode": "acceleration"})  # an int for a float
    assert p["max_age"] == 1.0 and p["mode"] == "acceleration" and p["rate"] == 30.0
    assert p.given == ("mode", "max_age")
    assert descriptor.description == "s, older input: hover"
    (span,) = descriptor.floating_point_range
    assert descriptor.read_only and (span.from_value, span.to_value) == (0.001, 10.0)
    # a remapped topic is used under its new name, and said
    remap = ("--ros-args", "-r", "/cmd_vel:=/drone/cmd_vel", "-r", "/bot1/odom:=/mocap/bot1")
    p, _, shown = _declared({}, remap)
    assert p.given == ("cmd_vel",) and shown == ("/drone/cmd_vel", "/mocap/bot1")
    assert p.topic("cmd_vel") == "/cmd_vel"  # (what the node asks for: ROS remaps it)
    for overrides, text in (
        ({"mode": "sideways"}, "parameter mode of /nasfm_controller: 'sideways' is not one of "
                               "velocity, acceleration"),
        ({"sync": 1}, "parameter sync of /nasfm_controller: 1 is not true or false"),
    ):  # fmt: skip
        with pytest.raises(ValueError) as err:
            _declared(overrides)
        assert str(err.value) == text
    with (
        pytest.raises(ValueError, match=r"^argument '_mode:=acceleration': ROS 2 parameters"),
        ros2.session(["_mode:=acceleration"]),
    ):
        pass
    # on the command line: one line, exit 1, no traceback
    cmd = [*CLI, "ros2", "controller", "--models", str(files["models"]), "--env",
           str(files["envs"]["K"]), "--ros-args", "-p", "max_age:=50.0"]  # fmt: skip
    out = subprocess.run(cmd, env=dds, capture_output=True, text=True, timeout=120)
    errors = [s for s in out.stderr.splitlines() if s.startswith("error")]
    assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr
    assert errors == ["error: parameter max_age of /nasfm_controller: 50.0 is outside [0.001, 10]"]


def test_the_ros2_commands_say_in_one_line_when_rclpy_is_missing(files):
    script = "import sys; sys.modules['rclpy'] = None\nfrom nasfm.cli import main\nmain()"
    out = subprocess.run([sys.executable, "-c", script, "ros2", "sim", str(files["envs"]["K"])],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and lines[-1].startswith(
        "error: ROS 2 (rclpy) is not installed: pip install 'nasfm[ros2]'"
    ), out.stderr


def _readme_deploy_lines() -> list[str]:
    """The README's deploy block, as written: its export, ROS 2 run and bag lines."""
    import re

    text = (HERE.parent / "README.md").read_text()
    section = text[text.index("## Deploy on a drone") :]
    block = re.search(r"```bash\n(.*?)```", section, flags=re.S).group(1).replace("\\\n", " ")
    lines = [line.split("#", 1)[0].strip() for line in block.splitlines()]
    wanted = ("nasfm export onnx", "nasfm ros2 run", "nasfm export bag", "nasfm import bag")
    return [line for line in lines if line.startswith(wanted)]


def test_the_readme_deploy_commands_run_as_written(dds, files, tmp_path):
    """In a folder with ``models/`` and ``envs/Lab-0000.yaml`` (tiny ones), the README's export,
    software-in-the-loop, bag export and bag import lines run as written, in order."""
    import shlex
    import shutil

    lines = _readme_deploy_lines()
    assert [" ".join(line.split()[:3]) for line in lines] == [
        "nasfm export onnx", "nasfm ros2 run", "nasfm export bag", "nasfm import bag"]  # fmt: skip
    shutil.copytree(files["models"], tmp_path / "models",
                    ignore=shutil.ignore_patterns("*.onnx"))  # fmt: skip
    (tmp_path / "envs").mkdir()
    shutil.copy(files["envs"]["Lab"], tmp_path / "envs" / "Lab-0000.yaml")
    for line in lines:
        if line.startswith("nasfm import bag"):  # the README's recorded flight: this episode's
            shutil.copy(tmp_path / "ep.mcap", tmp_path / "flight.mcap")
        out = subprocess.run([*CLI, *shlex.split(line)[1:]], cwd=tmp_path, env=dds,
                             capture_output=True, text=True, timeout=180)  # fmt: skip
        assert out.returncode == 0, f"{line}\n{out.stdout}{out.stderr}"
    flown, back = load_episode(tmp_path / "ep.parquet"), load_episode(tmp_path / "flight.parquet")
    assert back.frames == flown.frames and np.array_equal(back.contact, flown.contact)
    np.testing.assert_allclose(back.drone_pos, flown.drone_pos, atol=1e-6)


def test_ros2_bench_times_the_node_over_dds(dds, files, tmp_path):
    """``nasfm ros2 bench``: the node answers the odometry it is sent, and the figures say so
    (their size is the machine's: asserted only to be what they are)."""
    cmd = [*CLI, "ros2", "bench", "--models", str(files["models"]), "--env",
           str(files["envs"]["K"]), "--rate", "100", "--seconds", "1", "--domain", str(DOMAIN),
           "--json"]  # fmt: skip
    out = subprocess.run(cmd, env=dds, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stdout + out.stderr
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["published_hz"] == 100.0 and 150 <= figures["sent"] <= 201  # 2 s at 100 Hz
    assert figures["sent"] // 2 <= figures["commands"] <= figures["sent"]  # one per odometry
    assert isinstance(figures["hovers"], int)  # the watchdog's hovers: counted apart
    assert 0.0 < figures["latency_median_ms"] <= figures["latency_p99_ms"] < 1000.0
    assert 50.0 <= figures["sustained_hz"] <= 110.0
    assert 0.0 < figures["core_onnx_median_us"] <= figures["core_onnx_p99_us"]
    assert "core_npz_median_us" not in figures  # the vehicle's files: .onnx only


def test_the_vehicles_install_flies_onnx_files_without_torch(dds, files, tmp_path):
    """``pip install 'nasfm[deploy,ros2]'`` has no torch nor scikit-learn: ``nasfm ros2 run``
    flies a folder of .onnx files alone with both unimportable (checked once in a fresh venv:
    docs/deploy.md)."""
    import shutil

    onnx = tmp_path / "models"
    onnx.mkdir()
    for f in files["models"].glob("*.onnx"):
        shutil.copy(f, onnx)
    script = ("import sys\nsys.modules['torch'] = sys.modules['sklearn'] = None\n"
              "from nasfm.cli import main\nmain()")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", script, "ros2", "run", str(files["envs"]["K"]),
                          "--models", str(onnx), "--out", str(tmp_path / "ep.parquet")],
                         env=dds, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["frames"] == 121 and summary["missed_commands"] == 0


def test_ros2_run_flies_on_sensed_obstacles_and_people(dds, files, tmp_path):
    """The simulator publishes its range returns (PointCloud2) and the people it detects
    (PoseArray); the controller flies on them instead of the map and the bots' odometry."""
    env_file = tmp_path / "C.yaml"
    save_env(generate("C", 0, 0).model_copy(update={"time_limit": 4.0}), env_file)
    ep_file = tmp_path / "ep.parquet"
    args = ["sensed:=true", "obstacles:=points", "people:=detections", "scan_max_age:=5",
            "people_max_age:=5"]  # fmt: skip
    ros_args = ["--ros-args", *(w for a in args for w in ("-p", a))]
    out = subprocess.run([*CLI, "ros2", "run", str(env_file), "--models", str(files["models"]),
                          "--out", str(ep_file), *ros_args],
                         env=dds, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["frames"] == 121 and summary["missed_commands"] == 0
    controller = out.stderr.split("nasfm controller (ROS 2) runs:")[1]
    assert (
        "sensed     obstacles from PointCloud2 on /nasfm/points (frame 'drone', stale after "
        "5 s), not the map; bots from PoseArray on /nasfm/people (tracked"
    ) in controller
    assert "/bot1/odom" not in controller.split("  set ")[0]  # (bots: detected only)
    assert "refused: " not in out.stderr and "hover: stale" not in out.stderr
    assert "no controller connected" not in out.stderr  # (the sim waits for no bot's odometry)
    episode = load_episode(ep_file)
    assert np.linalg.norm(episode.drone_pos[-1] - episode.drone_pos[0]) > 0.1  # it flew
