"""The ROS 1 nodes over a real roscore (loopback, a free port; started and stopped here)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

import deploy_models
from nasfm.deploy.onnx import export_folder
from nasfm.episodes.store import episode_summary, load_episode
from nasfm.learn.learned import parse_learned
from nasfm.sim.conditions import parse_conditions
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Contact
from nasfm.world.generate import generate
from nasfm.world.spec import load_env, save_env

HERE = Path(__file__).parent
CLI = [sys.executable, "-c", "from nasfm.cli import main; main()"]


def _learned(arg):
    """The learned controller of ``nasfm:ARG`` (as ``--controller`` builds it)."""
    return parse_learned(arg).build()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """Kill a process started in its own session, with its whole group."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


@pytest.fixture(scope="module")
def roscore(tmp_path_factory):
    """A roscore on a free loopback port; yields the environment that points nodes at it."""
    home = tmp_path_factory.mktemp("ros")
    port = _free_port()
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
        "PYTHONPATH": os.pathsep.join([str(HERE.parent / "src"), str(HERE)]),
    }
    env.pop("ROS_HOSTNAME", None)
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
        for _ in range(600):
            with contextlib.suppress(OSError):
                if master.getSystemState("/test")[0] == 1:
                    break
            assert proc.poll() is None, "roscore exited"
            time.sleep(0.1)
        else:
            raise AssertionError("roscore did not answer in 60 s")
        yield env
    finally:
        _stop(proc)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Tiny models (npz + onnx) and short K and Lab environment files."""
    root = tmp_path_factory.mktemp("deploy")
    models = deploy_models.train(root / "models")
    export_folder(models, models)
    envs = {}
    for kind in ("K", "Lab"):
        envs[kind] = root / f"{kind}.yaml"
        save_env(generate(kind, 0, 0).model_copy(update={"time_limit": 4.0}), envs[kind])
    return {"models": models, "envs": envs, "root": root}


@contextlib.contextmanager
def _node(args, env, log: Path, **kw):
    with open(log, "w") as out:
        proc = subprocess.Popen([*CLI, *args], env=env, start_new_session=True, stdout=out,
                                stderr=subprocess.STDOUT, **kw)  # fmt: skip
        try:
            yield proc
        finally:
            _stop(proc)


@pytest.mark.parametrize(
    ("kind", "mode", "flight", "area"),
    [("K", "velocity", "ideal", "true"), ("Lab", "acceleration", "ideal", "false"),
     ("Lab", "acceleration", "quadrotor+mocap+gusts", "true")],
)  # fmt: skip
def test_the_nodes_fly_an_environment_as_simulate_does(
    roscore, files, tmp_path, kind, mode, flight, area
):
    """The path over ROS is simulate's under the same conditions. ``simulate`` has no area
    brake: where its flight touches the bounds (Lab, ideal) the node runs with ``_area:=false``
    and touches them too; elsewhere the area is on and never reached."""
    env_file = files["envs"][kind]
    ep_file = tmp_path / "ep.parquet"
    sim_args = ["ros", "sim", str(env_file), "--out", str(ep_file), "--flight", flight,
                "_lockstep:=true"]  # fmt: skip
    ctrl_args = ["ros", "controller", "--models", str(files["models"]), "--env", str(env_file),
                 f"_mode:={mode}", "_sync:=true", "_max_age:=5.0",
                 f"_area:={area}"]  # (parameters persist on the master: say all)  # fmt: skip
    with _node(ctrl_args, roscore, tmp_path / "controller.log"):
        sim = subprocess.run([*CLI, *sim_args],
                             env=roscore, capture_output=True, text=True, timeout=240,
                             start_new_session=True)  # fmt: skip
    log = (tmp_path / "controller.log").read_text()
    assert sim.returncode == 0, sim.stdout + sim.stderr + log
    # start-up: what it runs, and which parameters came from the parameter server
    assert "nasfm controller (ROS 1) runs:" in log and "timing     lockstep (sync)" in log
    assert (f"set        mode={mode}, max_age=5, sync=true, area={area} (from the parameter "
            "server; the rest are defaults)") in log  # fmt: skip
    assert "timing       lockstep: each frame waits up to 1 s" in sim.stderr + sim.stdout
    summary = json.loads(sim.stdout.strip().splitlines()[-1])
    conditions = parse_conditions(flight)
    (reference,) = rollout([load_env(env_file)], _learned(str(files["models"])),
                           conditions=conditions)  # fmt: skip
    expected = episode_summary(reference)
    assert summary["missed_commands"] == 0
    assert summary.get("conditions") == (None if conditions.is_ideal else conditions.label)
    assert summary["frames"] == expected["frames"] == 121  # 4 s to the end at 30 Hz
    assert summary["outcome"] == expected["outcome"]
    assert abs(summary["mean_metric"] - expected["mean_metric"]) <= 0.05
    episode = load_episode(ep_file)
    # the path flown over ROS is simulate's under the same conditions, and so are its contacts
    assert np.abs(episode.drone_pos - reference.drone_pos).max() < 0.05  # m
    np.testing.assert_array_equal(episode.contact, reference.contact)
    if not conditions.is_ideal:  # flown under the conditions: their path, not the ideal one
        (ideal,) = rollout([load_env(env_file)], _learned(str(files["models"])))
        assert np.abs(episode.drone_pos - ideal.drone_pos).max() > 0.2  # m (0.47 here)
    assert episode.frames == 121 and episode_summary(episode)["mean_metric"] == pytest.approx(
        summary["mean_metric"]
    )
    if area == "false":  # simulate's flight reaches the room's bounds, and so does this one
        assert np.any(episode.contact & Contact.BOUNDS)
    elif kind == "Lab":  # the area constraint: never at the room's bounds
        assert not np.any(episode.contact & Contact.BOUNDS)
        lo, hi = (np.array(v) for v in (episode.env.bounds.min, episode.env.bounds.max))
        assert np.all(episode.drone_pos > lo) and np.all(episode.drone_pos < hi)


class _Probe:
    """The probe node's output, read in a thread: command times and values."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.cmds: list[tuple[float, np.ndarray]] = []
        self.status: list[tuple[float, str]] = []
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            words = line.split()
            if words[:1] == ["ready"]:
                self.ready.set()
            elif words[:1] == ["cmd"]:
                self.cmds.append((float(words[1]), np.array([float(w) for w in words[2:5]])))
            elif words[:1] == ["status"]:
                self.status.append((float(words[1]), " ".join(words[2:])))

    def send(self, text: str) -> None:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def between(self, a: float, b: float) -> list[np.ndarray]:
        return [v for t, v in list(self.cmds) if a <= t <= b]

    def wait_for(self, n: int, timeout: float) -> None:
        end = time.time() + timeout
        while len(self.cmds) < n and time.time() < end:
            time.sleep(0.05)
        assert len(self.cmds) >= n, f"{len(self.cmds)} commands in {timeout} s"


def test_pause_hovers_and_lost_odometry_hovers_within_100_ms(roscore, files, tmp_path):
    env_file = files["root"] / "K-long.yaml"
    save_env(generate("K", 0, 0).model_copy(update={"time_limit": 120.0}), env_file)
    # (parameters persist on the master: say all)
    ctrl_args = ["ros", "controller", "--models", str(files["models"]), "--env", str(env_file),
                 "_mode:=velocity", "_sync:=false", "_max_age:=0.08",
                 "_watchdog_rate:=100"]  # fmt: skip
    sim_args = ["ros", "sim", str(env_file), "_lockstep:=false"]  # (parameters persist: say all)
    probe_cmd = [sys.executable, str(HERE / "ros_probe.py")]
    with (
        _node(ctrl_args, roscore, tmp_path / "controller.log"),
        open(tmp_path / "probe.log", "w") as err,
    ):
        pipe = subprocess.PIPE
        probe_proc = subprocess.Popen(probe_cmd, env=roscore, start_new_session=True, text=True,
                                      stdin=pipe, stdout=pipe, stderr=err)  # fmt: skip
        try:
            probe = _Probe(probe_proc)
            assert probe.ready.wait(60)
            with _node(sim_args, roscore, tmp_path / "sim.log") as sim:
                probe.wait_for(30, timeout=90)
                assert any(np.abs(v).max() > 0 for _, v in probe.cmds)
                # pause: hover is published (the drone must not fly its last setpoint on)
                t_pause = time.time()
                probe.send("pause 1")
                time.sleep(1.5)
                t_resume = time.time()
                probe.send("pause 0")
                time.sleep(1.0)
                paused = probe.between(t_pause + 0.2, t_resume)
                assert len(paused) >= 5 and all(not v.any() for v in paused)
                assert any(np.abs(v).max() > 0 for v in probe.between(t_resume + 0.2, time.time()))
                # the odometry publisher dies: hover within 0.1 s, and hover only
                os.killpg(sim.pid, signal.SIGKILL)
                t_kill = time.time()
                time.sleep(1.0)
            after = [(t, v) for t, v in list(probe.cmds) if t > t_kill]
            hover = [t for t, v in after if not v.any()]
            assert hover and hover[0] - t_kill <= 0.1, (t_kill, after[:5])
            assert all(not v.any() for t, v in after if t > hover[0])
            said = [text for _, text in probe.status]
            assert "hover: paused" in said, said
            assert any(text.startswith("hover: lost: no ") for text in said), said
        finally:
            _stop(probe_proc)


def test_sensed_inputs_are_refused_by_the_ros1_node_in_one_line(roscore, files):
    """The ROS 1 node reads no scan nor detections: asked to, it says so and exits 1 (under
    another node name, so that the parameter it leaves on the master reaches no other test)."""
    cmd = [*CLI, "ros", "controller", "--models", str(files["models"]), "--env",
           str(files["envs"]["K"]), "__name:=nasfm_sensed", "_obstacles:=points"]  # fmt: skip
    out = subprocess.run(cmd, env=roscore, capture_output=True, text=True, timeout=120,
                         start_new_session=True)  # fmt: skip
    errors = [s for s in out.stderr.splitlines() if s.startswith("error")]
    assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr
    assert errors == ["error: parameter obstacles of /nasfm_sensed: 'points': sensed inputs "
                      "need the ROS 2 node (nasfm ros2 controller)"]  # fmt: skip


def test_ros_bench_times_the_node_over_its_own_roscore(files, tmp_path):
    """``nasfm ros bench`` starts a roscore of its own, the node, and times one answer per
    odometry sent (the watchdog's hovers counted apart; their sizes are the machine's)."""
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    cmd = [*CLI, "ros", "bench", "--models", str(files["models"]), "--env",
           str(files["envs"]["K"]), "--rate", "100", "--seconds", "1", "--json"]  # fmt: skip
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180,
                         start_new_session=True)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["published_hz"] == 100.0 and 150 <= figures["sent"] <= 201  # 2 s at 100 Hz
    assert figures["sent"] // 2 <= figures["commands"] <= figures["sent"]  # one per odometry
    assert isinstance(figures["hovers"], int)
    assert 0.0 < figures["latency_median_ms"] <= figures["latency_p99_ms"] < 1000.0
    assert 50.0 <= figures["sustained_hz"] <= 110.0
