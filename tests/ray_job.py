"""The Ray executor's checks, run in a process of their own by ``test_record.py``.

A Ray driver whose raylet dies ends its own process (``_exit(1)``); run inside pytest,
that would end the whole test run without a word. Here it ends only this process, and
the test reports what Ray wrote. Prints one JSON object; argument: the output folder.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import ray

from nasfm.episodes.executor import RayExecutor
from nasfm.episodes.record import record
from nasfm.pipeline.cache import cached_json
from nasfm.pipeline.runner import Piece, Runner


def _piece(cache: str, n: int, log) -> dict:
    """A stage runner's piece: its output (and the process it was computed in) cached."""
    return cached_json(Path(cache), "ray-piece", n, lambda: {"n": n * n, "pid": os.getpid()})[0]


def main(out: str) -> None:
    # Only what the test needs, and nothing a container may lack: the loopback address
    # (no network interface needed), a small object store in /tmp (a container's /dev/shm
    # can be a few MB; the results are small).
    ray.init(
        num_cpus=1,
        include_dashboard=False,
        object_store_memory=100 * 2**20,
        _plasma_directory=tempfile.gettempdir(),
        _node_ip_address="127.0.0.1",
    )
    try:
        ex = RayExecutor()
        done = sorted((c.index, c.result) for c in ex.map(math.factorial, [4, 2]))
        try:
            list(ex.map(math.factorial, [-1]))
            error = ""
        except ValueError as e:
            error = str(e)
        (threads,) = ex.map(os.getenv, ["NUMBA_NUM_THREADS"])  # one thread per Ray task
        summary = record("A", 2, 0, None, out, executor=ex, chunk=2, progress=False)
        cache = os.path.join(out, "cache")
        runner = Runner(Path(cache), workers=1, log=print, executor="ray")
        pieces = [Piece("ray-piece", n, functools.partial(_piece, cache, n)) for n in (3, 4)]
        pieces_out = runner.run(pieces)
        still_up = ray.is_initialized()  # an instance it did not start is left running
    finally:
        ray.shutdown()
    print(json.dumps({
        "done": done,
        "error": error,
        "threads": threads.result,
        "still_up": still_up,
        "recorded": summary.recorded,
        "skipped": summary.skipped,
        "pieces": [p["n"] for p in pieces_out],
        "all_elsewhere": all(p["pid"] != os.getpid() for p in pieces_out),
    }))  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1])
