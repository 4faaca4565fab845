"""The stage runner keeps one worker pool for all its runs, started only when pieces are missing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from functools import partial

import pytest

from nasfm.pipeline.cache import cached_json
from nasfm.pipeline.runner import Piece, Runner


def _pid_piece(cache, name, log):
    """A piece whose output is the process that computed it (top level: runs in a worker)."""
    if name == "bad":
        raise RuntimeError("this piece fails")
    return cached_json(cache, "pid", name, lambda: {"pid": os.getpid()})[0]["pid"]


def _pieces(runner, names):
    return [Piece("pid", n, partial(_pid_piece, runner.cache, n)) for n in names]


def test_one_pool_serves_every_run_and_ends_with_close(tmp_path):
    runner = Runner(tmp_path, workers=2, log=lambda line: None)
    assert runner.run(_pieces(runner, ["lone"])) == [os.getpid()]  # one piece: here, no pool
    assert "pool" not in runner._held
    first = runner.run(_pieces(runner, ["a", "b", "c"]))
    second = runner.run(_pieces(runner, ["d", "e", "f", "a"]))
    assert second[-1] == first[0]  # a cached piece is read back, not computed again
    pids = set(first) | set(second)
    assert os.getpid() not in pids and 1 <= len(pids) <= 2  # the same two workers, both runs
    pool = runner.pool()
    assert pool.pools_started == 1
    assert runner.run(_pieces(runner, ["a", "b"])) == first[:2]  # all cached: nothing started
    runner.close()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


def test_a_failed_run_ends_the_pool_and_the_next_run_starts_one(tmp_path):
    runner = Runner(tmp_path, workers=2, log=lambda line: None)
    with pytest.raises(RuntimeError, match="this piece fails"):
        runner.run(_pieces(runner, ["x", "bad"]))
    assert runner.pool()._kept is None
    assert len(runner.run(_pieces(runner, ["y", "z"]))) == 2
    assert runner.pool().pools_started == 2
    runner.close()


_HOLDER = """
import sys, time
sys.path.insert(0, {tests!r})
from test_runner_pool import _pieces
from pathlib import Path
from nasfm.pipeline.runner import Runner
runner = Runner(Path({cache!r}), workers=2, log=lambda line: None)
print(*set(runner.run(_pieces(runner, ["a", "b", "c"]))), flush=True)
time.sleep(60)
"""


def test_kept_workers_die_with_a_killed_parent(tmp_path):
    code = _HOLDER.format(tests=os.path.dirname(__file__), cache=str(tmp_path))
    with subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) as p:
        try:
            pids = [int(w) for w in p.stdout.readline().split()]
            assert pids and all(_alive(pid) for pid in pids)  # idle, kept between runs
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=10)
        finally:
            p.kill()
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in pids)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:  # an unreaped process still answers: a zombie is gone
            return f.read().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False
