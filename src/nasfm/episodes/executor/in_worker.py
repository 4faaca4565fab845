"""What runs inside a worker: its share of the threads, progress reports, dying with its parent."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from .base import ProgressCallback, R, T

#: Variables that size the thread pools of numerical libraries; set in each worker.
_THREAD_VARIABLES = (
    "NUMBA_NUM_THREADS",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)


def _thread_env(threads: int) -> dict[str, str]:
    """The thread variables a worker gets: ``threads``, or the value set in this process."""
    return {name: os.environ.get(name, str(threads)) for name in _THREAD_VARIABLES}


def _limit_threads(threads: int) -> None:
    """Let numba and the BLAS libraries of this process use ``threads`` threads at most.

    Variables the user set are kept. ``NUMBA_NUM_THREADS`` is never changed here: numba
    re-reads it whenever it compiles, and a value other than the size of its running
    pool is an error; numba's threads are capped through :func:`nasfm._threads.limit`.
    """
    for name in _THREAD_VARIABLES:
        if name != "NUMBA_NUM_THREADS":
            os.environ.setdefault(name, str(threads))
    # imported here, after the variables are set: numba reads them when first imported
    from ..._threads import limit

    limit(threads)


#: In a worker: the queue progress reports go to, and the index of the task being run.
_PROGRESS: Any = None
_CURRENT_TASK = -1
#: In-process runs: the parent's callback, called directly.
_IN_PROCESS_CALLBACK: ProgressCallback | None = None


def report_progress(amount: float) -> None:
    """Tell the parent that the running task advanced by ``amount`` (no-op when unheard)."""
    if _IN_PROCESS_CALLBACK is not None:
        _IN_PROCESS_CALLBACK(_CURRENT_TASK, amount)
    elif _PROGRESS is not None:
        with contextlib.suppress(Exception):  # progress must never fail a task
            _PROGRESS.put((_CURRENT_TASK, amount))


def _die_with_parent(parent: int) -> None:
    """End this worker when its parent ends (:mod:`nasfm.episodes.executor`)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes  # standard library; only Linux has prctl

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent ended before the prctl
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="nasfm-parent-watchdog", daemon=True).start()


def _init_worker(threads: int, parent: int, progress: Any) -> None:
    """Pool initializer: die with the parent, hold the threads, keep the progress queue."""
    global _PROGRESS
    _die_with_parent(parent)
    _PROGRESS = progress
    _limit_threads(threads)


def _run_limited(fn: Callable[[T], R], task: T, threads: int, index: int = -1) -> R:
    """Run one task in a worker, with the worker's share of the threads."""
    global _CURRENT_TASK
    _limit_threads(threads)
    _CURRENT_TASK = index
    return fn(task)


def _run_in_process(
    fn: Callable[[T], R], task: T, index: int, on_progress: ProgressCallback | None
) -> R:
    """Run one task in this process (no pool); its reports go straight to ``on_progress``."""
    global _CURRENT_TASK, _IN_PROCESS_CALLBACK
    _CURRENT_TASK, _IN_PROCESS_CALLBACK = index, on_progress
    try:
        return fn(task)
    finally:
        _CURRENT_TASK, _IN_PROCESS_CALLBACK = -1, None
