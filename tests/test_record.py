"""Recording demonstrations: the executor, ``nasfm record``, resume and determinism."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.episodes.executor import LocalExecutor, RayExecutor, make_executor
from nasfm.episodes.record import MANIFEST_NAME, episode_path
from nasfm.episodes.store import load_episode
from nasfm.sim.state import Outcome

runner = CliRunner()
HERE = Path(__file__).parent


def _record_cli(*args: str) -> dict:
    """Run ``nasfm record ARGS --json -q``; the summary of its one job."""
    result = runner.invoke(app, ["record", *args, "--json", "-q"])
    assert result.exit_code == 0, result.output
    (summary,) = json.loads(result.stdout)
    return summary


def _same_episode(a, b) -> bool:
    arrays = [f.name for f in dataclasses.fields(a) if isinstance(getattr(a, f.name), np.ndarray)]
    return (
        a.env == b.env
        and (a.controller, a.outcome) == (b.controller, b.outcome)
        and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in arrays)
    )


@pytest.fixture(scope="module")
def job_a(tmp_path_factory):
    """Four A episodes recorded in-process, two per batched rollout."""
    out = tmp_path_factory.mktemp("job") / "A"
    summary = _record_cli("-t", "A", "-n", "4", "-o", str(out), "--workers", "1", "--chunk", "2")
    return out, summary


# ----------------------------------------------------------------------------- executor


@pytest.mark.parametrize("workers", [1, 2])
def test_local_executor_yields_every_result(workers):
    tasks = [5, 3, 0, 7, 1]
    done = list(LocalExecutor(workers).map(math.factorial, tasks))
    assert sorted(c.index for c in done) == list(range(len(tasks)))
    for c in done:
        assert c.task == tasks[c.index]
        assert c.result == math.factorial(c.task)


def numba_threads(_):
    """A worker's numba thread count (top level: pickled into the workers)."""
    import numba

    return numba.get_num_threads()


def test_local_workers_get_their_share_of_the_threads():
    ex = LocalExecutor(2)
    done = list(ex.map(numba_threads, [0, 0]))
    assert [c.result for c in done] == [ex.threads_per_worker] * 2


def test_local_executor_raises_a_task_error():
    with pytest.raises(ValueError, match="negative"):
        list(LocalExecutor(2).map(math.factorial, [3, -1, 4]))


def test_make_executor_checks_its_arguments():
    assert make_executor("local", 3).workers == 3
    assert isinstance(make_executor("ray", 1), RayExecutor)
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("dask")
    with pytest.raises(ValueError, match="≥ 1"):
        make_executor("local", 0)
    with pytest.raises(ValueError, match="Ray executor only"):
        make_executor("local", 1, address="auto")


# ----------------------------------------------------------------------------- record


def test_small_job_writes_every_episode_and_a_manifest(job_a):
    out, summary = job_a
    assert (summary["episodes"], summary["recorded"], summary["skipped"]) == (4, 4, 0)
    assert summary["controller"] == "expert"
    frames = 0
    for i in range(4):
        ep = load_episode(episode_path(out, "A", i))
        assert (ep.env.meta.type, ep.env.meta.index, ep.controller) == ("A", i, "expert")
        frames += ep.frames
    assert summary["frames"] == frames
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert (manifest["env_type"], manifest["seed"], manifest["controller"]) == ("A", 0, "expert")
    assert manifest["indices"] == [0, 1, 2, 3]
    assert [e["file"] for e in manifest["episodes"]] == [f"A-000{i}.parquet" for i in range(4)]
    assert sum(e["frames"] for e in manifest["episodes"]) == frames
    assert [e["batch"] for e in manifest["episodes"]] == [[0, 1], [0, 1], [2, 3], [2, 3]]
    assert not list(out.glob(".*.tmp"))  # no temporary file left behind


def test_the_same_job_gives_identical_episodes_with_two_workers(job_a, tmp_path):
    out, _ = job_a
    again = tmp_path / "A"
    summary = _record_cli("-t", "A", "-n", "4", "-o", str(again), "--workers", "2", "--chunk", "2")
    assert summary["recorded"] == 4
    for i in range(4):
        a = load_episode(episode_path(out, "A", i))
        b = load_episode(episode_path(again, "A", i))
        assert _same_episode(a, b), f"episode {i} differs"


def test_resume_redoes_only_the_missing_and_the_corrupted(job_a, tmp_path):
    out = tmp_path / "A"
    shutil.copytree(job_a[0], out)
    episode_path(out, "A", 1).unlink()
    episode_path(out, "A", 2).write_bytes(b"not a parquet file")
    kept = {i: episode_path(out, "A", i).stat().st_mtime_ns for i in (0, 3)}

    summary = _record_cli("-t", "A", "-n", "4", "-o", str(out), "--workers", "1", "--chunk", "2")
    assert (summary["recorded"], summary["skipped"], summary["corrupt"]) == (2, 2, 1)
    assert {i: episode_path(out, "A", i).stat().st_mtime_ns for i in (0, 3)} == kept
    for i in (1, 2):
        assert load_episode(episode_path(out, "A", i)).env.meta.index == i
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["indices"] == [0, 1, 2, 3]
    # the two redone episodes were flown together; the kept ones keep their batch
    assert [e["batch"] for e in manifest["episodes"]] == [[0, 1], [1, 2], [1, 2], [2, 3]]

    summary = _record_cli("-t", "A", "-n", "4", "-o", str(out), "--workers", "1")
    assert (summary["recorded"], summary["skipped"]) == (0, 4)


def test_a_folder_of_another_set_is_refused(job_a):
    out, _ = job_a
    result = runner.invoke(app, ["record", "-t", "A", "-n", "4", "-o", str(out), "--seed", "1"])
    assert result.exit_code == 1
    assert "seed 0" in result.output and "another folder" in result.output


def test_paths_and_collision_use_their_default_controllers(tmp_path):
    paths = _record_cli("-t", "Paths", "-n", "2", "-o", str(tmp_path / "Paths"), "-w", "1")
    assert paths["controller"] == "follow"
    assert load_episode(episode_path(tmp_path / "Paths", "Paths", 0)).controller == "follow"

    coll = _record_cli("-t", "Collision", "-n", "3", "-o", str(tmp_path / "Coll"), "-w", "1")
    assert coll["controller"] == "straight"
    assert coll["outcomes"] == {"COLLISION": 3}
    for i in range(3):
        ep = load_episode(episode_path(tmp_path / "Coll", "Collision", i))
        assert ep.outcome is Outcome.COLLISION
        assert ep.contact[-1] != 0


def test_ray_executor_runs_a_job_on_a_local_instance(job_a, tmp_path):
    # in a process of its own: a Ray driver that loses its raylet ends its process
    # no usage reports (no network here) and no memory monitor killing workers of a busy machine
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_memory_monitor_refresh_ms": "0"}
    proc = subprocess.run([sys.executable, str(HERE / "ray_job.py"), str(tmp_path / "A")],
                          capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert proc.returncode == 0, _ray_failure(proc)
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["done"] == [[0, 24], [1, 2]]
    assert "negative" in got["error"]
    assert got["threads"] == os.environ.get("NUMBA_NUM_THREADS", "1")
    assert got["still_up"]
    assert (got["recorded"], got["skipped"]) == (2, 0)
    # the stage runner's pieces ran as Ray tasks (not in the driver), in order, cached
    assert got["pieces"] == [9, 16] and got["all_elsewhere"]
    for i in range(2):  # the same chunk as job_a's first one: the same bits
        a = load_episode(episode_path(job_a[0], "A", i))
        b = load_episode(episode_path(tmp_path / "A", "A", i))
        assert _same_episode(a, b)


def _ray_failure(proc: subprocess.CompletedProcess) -> str:
    """What the Ray process and its raylet wrote, for a failed run."""
    logs = Path(tempfile.gettempdir()) / "ray" / "session_latest" / "logs"
    raylet = logs / "raylet.out"
    tail = raylet.read_text(errors="replace")[-3000:] if raylet.is_file() else "(no raylet log)"
    return f"exit {proc.returncode}\nstderr:\n{proc.stderr[-4000:]}\nraylet.out:\n{tail}"


@pytest.mark.slow
def test_workers_compile_their_kernels_with_a_cold_cache(tmp_path):
    # a pool worker that compiles (no numba cache yet) must not trip over its thread settings
    import subprocess
    import sys

    code = (
        "from nasfm.episodes.record import record\n"
        f"s = record('B', 2, 0, None, {str(tmp_path / 'out')!r}, workers=2, chunk=1,"
        " progress=False)\n"
        "assert s.recorded == 2, s\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_NUM_THREADS", None)
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert len(list((tmp_path / "out").glob("*.parquet"))) == 2
