"""Processes and data: workers die with `record`, runs into one folder never mix, damaged
cached stages are rebuilt; and the command-line polish of issue 13."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from nasfm.cli import app

runner = CliRunner()
CLI = [sys.executable, "-c", "from nasfm.cli import main; main()"]


def _record(out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, "record", "--type", "A", "--out", str(out), "--quiet", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _children(pid: int) -> list[int]:
    """Live pool workers (spawned processes) whose parent is ``pid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z" and "spawn_main" in cmd:
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_record_ends_its_workers(sig, tmp_path):
    proc = _record(tmp_path / "demos", "--count", "4", "--workers", "2", "--chunk", "1")
    deadline = time.monotonic() + 240
    workers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        workers = _children(proc.pid)
    assert len(workers) == 2, proc.communicate()
    os.kill(proc.pid, sig)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)


def _wait_for(path: Path, proc: subprocess.Popen, seconds: float = 240) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert path.exists(), proc.communicate()


def test_a_second_record_into_a_busy_folder_stops_in_one_line(tmp_path):
    out = tmp_path / "demos"
    first = _record(out, "--count", "2", "--chunk", "1", "--workers", "1", "--seed", "0")
    _wait_for(out / ".claims", first)
    other_seed = runner.invoke(app, ["record", "--type", "A", "--out", str(out), "--count",
                                     "1", "--seed", "1", "--workers", "1", "-q"])  # fmt: skip
    same_range = runner.invoke(app, ["record", "--type", "A", "--out", str(out), "--count",
                                     "1", "--seed", "0", "--workers", "1", "-q"])  # fmt: skip
    assert first.poll() is None, "the first run ended before the others were tried"
    for result, needle in ((other_seed, "of seed 0"), (same_range, f"(pid {first.pid})")):
        assert result.exit_code == 1
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], result.stderr
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["seed"], manifest["indices"]) == (0, [0, 1])
    assert sorted(p.name for p in out.glob("*.parquet")) == ["A-0000.parquet", "A-0001.parquet"]


def test_disjoint_ranges_at_once_keep_every_manifest_entry(tmp_path):
    out = tmp_path / "demos"
    runs = [
        _record(
            out,
            "--count",
            "3",
            "--start",
            str(s),
            "--chunk",
            "1",
            "--workers",
            "1",
            "--controller",
            "follow",
        )  # fmt: skip
        for s in (0, 3)
    ]
    for proc in runs:
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["indices"] == list(range(6))
    assert [e["index"] for e in manifest["episodes"]] == list(range(6))
    assert not list((out / ".claims").iterdir())  # every claim released


# ----------------------------------------------------------------------------- cached stages


def test_a_damaged_cached_file_rebuilds_its_stage(tmp_path):
    from nasfm.pipeline.cache import cached_files

    model = tmp_path / "policy-AB-mlp3.npz"
    calls = []

    def compute():
        calls.append(1)
        model.write_bytes(b"weights" * 100)
        return {"file": str(model)}

    def files(out):
        return [out["file"]]

    assert cached_files(tmp_path, "train", "k", compute, files)[1] is False
    assert cached_files(tmp_path, "train", "k", compute, files)[1] is True
    model.write_bytes(model.read_bytes()[:50])  # truncated
    assert cached_files(tmp_path, "train", "k", compute, files)[1] is False
    assert model.read_bytes() == b"weights" * 100
    assert cached_files(tmp_path, "train", "k", compute, files)[1] is True
    model.unlink()
    assert cached_files(tmp_path, "train", "k", compute, files)[1] is False
    assert len(calls) == 3


# ----------------------------------------------------------------------------- CLI polish


def _help(*args: str) -> str:
    result = runner.invoke(app, [*args, "--help"], env={"COLUMNS": "200"}, terminal_width=200)
    assert result.exit_code == 0, result.output
    return result.stdout


def test_simulate_help_lists_every_controller():
    from nasfm.cli.sim import CONTROLLER_NAMES
    from nasfm.control import CONTROLLERS

    assert sorted(CONTROLLER_NAMES) == sorted([*CONTROLLERS, "nasfm"])  # nasfm: learned models
    text = " ".join(_help("simulate").split())
    for name in CONTROLLERS:
        assert name in text


def test_train_help_shows_the_real_default_epochs():
    from nasfm.cli.learn import DEFAULT_EPOCHS
    from nasfm.learn.train import TrainConfig

    assert TrainConfig().epochs == DEFAULT_EPOCHS
    text = " ".join(_help("train").split())
    assert f"(default: {DEFAULT_EPOCHS})" in text and "TrainConfig" not in text


@pytest.mark.parametrize(
    "command",
    [
        (),
        ("env",),
        ("env", "generate"),
        ("env", "validate"),
        ("record",),
        ("simulate",),
        ("replay",),
        ("evaluate",),
        ("train",),
        ("dataset", "build"),
        ("tune", "asfm"),
        ("reproduce",),
        ("teleop",),
        ("tables", "learning"),
    ],  # fmt: skip
)
def test_help_never_cites_the_spec(command):
    assert "SPEC" not in _help(*command)


def test_types_read_as_elsewhere_and_an_unknown_one_is_plain():
    assert "A|B|D|K|L|M|C|Lab|Paths|Collision|all" in _help("env", "generate")
    assert "[more]" not in _help("dataset", "build").lower()
    result = runner.invoke(app, ["env", "generate", "--type", "X", "--out", "x"])
    assert result.exit_code == 2
    assert "Value error" not in result.output
    assert "'X' is not one of A, B, D, K, L, M, C, Lab" in " ".join(
        result.output.replace("│", " ").split()
    )
    lower = runner.invoke(app, ["env", "generate", "--type", "lab", "--count", "1", "--out",
                                "x", "--help"])  # fmt: skip
    assert lower.exit_code == 0


def test_one_episode_intervals_print_a_dash():
    from nasfm.cli.evaluate import _interval

    assert _interval(float("nan")) == "–"
    assert _interval(0.1234) == "0.123"


def test_readme_install_line_mentions_teleop():
    import re

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    assert re.search(r'pip install -e "\.\[(?:[a-z]+,)*teleop(?:,[a-z]+)*\]"', readme)


def test_gymnasium_ids_are_registered_and_the_default_env_plays():
    import gymnasium

    import nasfm.gym as ngym

    for t in ("A", "B", "D", "K", "L", "M", "C", "Lab"):
        assert f"nasfm/Companion-{t}-v0" in gymnasium.registry
    env = gymnasium.make("nasfm/Companion-v0")
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.unwrapped._env_type == ngym.DEFAULT_ENV_TYPE
    obs, reward, *_ = env.step(env.action_space.sample() * 0)
    assert 0.0 <= reward <= 1.0
    env.close()
    assert ngym.CompanionEnv()._env_type == "A"


# ----------------------------------------------------------------------------- progress


def _reporting_task(n: int) -> int:
    from nasfm.episodes.executor import report_progress

    for _ in range(n):
        report_progress(0.5)
    return n


@pytest.mark.parametrize("workers", [1, 2])
def test_tasks_report_progress_from_inside_workers(workers):
    from nasfm.episodes.executor import LocalExecutor

    heard: list[tuple[int, float]] = []
    done = list(
        LocalExecutor(workers, in_process=workers == 1).map(
            _reporting_task, [2, 4], on_progress=lambda i, a: heard.append((i, a))
        )
    )
    assert sorted(c.result for c in done) == [2, 4]
    assert sorted(heard) == [(0, 0.5)] * 2 + [(1, 0.5)] * 4
