"""One interface for parallel work: local processes by default, Ray for more than one machine.

An :class:`Executor` maps a function over a list of tasks and yields each
result as soon as it is ready, in any order, as a :class:`Completed` that names
its task (position and value). Functions and tasks must be picklable: a
function defined at the top level of an importable module, and plain data
(numbers, strings, tuples, lists, dicts) as tasks. Workers start fresh, so a
task carries everything needed to redo its work (e.g. a seed and an index, not
a prepared object).

- :class:`LocalExecutor` runs the tasks in ``workers`` processes of this
  machine (a ``spawn`` process pool: numba and threads do not survive
  ``fork``). ``workers=1`` runs them one after the other in this process, with
  no pool: for tests, debugging and profiling.
- :class:`RayExecutor` runs them as Ray tasks (one CPU each), on a local Ray
  instance or on the cluster at ``address``. Ray is an optional extra
  (``pip install 'nasfm[ray]'``). Results travel back through Ray; files a task
  writes land on the worker's disk, so on a cluster write to a shared folder.

Workers of :class:`LocalExecutor` die with their parent: on Linux each asks the
kernel for ``SIGKILL`` when its parent ends (``prctl(PR_SET_PDEATHSIG)``), and a
watchdog thread in each worker ends it when its parent's pid changes (other
systems, and a parent killed before the ``prctl``). So a ``record`` killed with
``SIGKILL`` or ``SIGTERM`` leaves no worker behind.

A task may report progress from inside a worker with :func:`report_progress`
(e.g. episodes finished within a batched rollout); ``map(..., on_progress=f)``
calls ``f(index, amount)`` in the parent as the reports arrive (local processes
and in-process runs; Ray tasks report only when they end).

Each worker limits the threads of numba (and of the BLAS libraries, where they
read the usual variables) to its share of the machine's cores, so that
``workers`` processes do not each start a thread per core.
"""

from __future__ import annotations

import contextlib
import enum
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Generic, NamedTuple, Protocol, TypeVar

__all__ = [
    "EXECUTORS",
    "Completed",
    "Executor",
    "ExecutorKind",
    "LocalExecutor",
    "RayExecutor",
    "default_workers",
    "make_executor",
    "report_progress",
]

T = TypeVar("T")
R = TypeVar("R")

#: Variables that size the thread pools of numerical libraries; set in each worker.
_THREAD_VARIABLES = (
    "NUMBA_NUM_THREADS",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)


class Completed(NamedTuple, Generic[T, R]):
    """One finished task: its position in the task list, the task itself and its result."""

    index: int
    task: T
    result: R


class Executor(Protocol):
    """Anything that runs ``fn`` on every task and yields the results as they complete."""

    @property
    def workers(self) -> int:
        """How many tasks run at the same time (at most)."""
        ...

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        on_progress: Callable[[int, float], None] | None = None,
    ) -> Iterator[Completed[T, R]]:
        """Run ``fn(task)`` for every task; yield a :class:`Completed` as each one ends.

        The first task that raises stops the map: tasks not yet started are
        cancelled and the exception is raised from the iterator. ``on_progress(index,
        amount)`` hears the :func:`report_progress` calls of the tasks, where supported.
        """
        ...


def default_workers() -> int:
    """All the cores of this machine (``os.cpu_count()``, at least 1)."""
    return max(1, os.cpu_count() or 1)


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
    from .._threads import limit

    limit(threads)


#: In a worker: the queue progress reports go to, and the index of the task being run.
_PROGRESS: Any = None
_CURRENT_TASK = -1
#: In-process runs: the parent's callback, called directly.
_IN_PROCESS_CALLBACK: Callable[[int, float], None] | None = None


def report_progress(amount: float) -> None:
    """Tell the parent that the running task advanced by ``amount`` (no-op when unheard)."""
    if _IN_PROCESS_CALLBACK is not None:
        _IN_PROCESS_CALLBACK(_CURRENT_TASK, amount)
    elif _PROGRESS is not None:
        with contextlib.suppress(Exception):  # progress must never fail a task
            _PROGRESS.put((_CURRENT_TASK, amount))


def _die_with_parent(parent: int) -> None:
    """End this worker when its parent ends (module docstring)."""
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


class LocalExecutor:
    """Tasks in ``workers`` processes of this machine; ``workers=1`` runs them in this process.

    Args:
        workers: processes, ≥ 1 (default: every core). Never more processes than tasks
            are started.
        threads_per_worker: numba / BLAS threads in each process (default: the cores
            divided by ``workers``, at least 1). Not applied when running in-process.
        in_process: run the tasks one by one in this process, with no pool (default:
            when ``workers`` is 1, or for a lone task). ``False`` with one worker gives
            a single child process held to ``threads_per_worker`` threads (e.g. to time
            one core).
    """

    def __init__(
        self,
        workers: int | None = None,
        threads_per_worker: int | None = None,
        in_process: bool | None = None,
    ) -> None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1, got {workers}")
        if threads_per_worker is not None and threads_per_worker < 1:
            raise ValueError(f"threads_per_worker must be ≥ 1, got {threads_per_worker}")
        self._workers = workers
        self.threads_per_worker = threads_per_worker or max(1, default_workers() // workers)
        self.in_process = workers == 1 if in_process is None else bool(in_process)
        self._auto = in_process is None

    @property
    def workers(self) -> int:
        return self._workers

    def __repr__(self) -> str:
        return f"LocalExecutor(workers={self._workers})"

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        on_progress: Callable[[int, float], None] | None = None,
    ) -> Iterator[Completed[T, R]]:
        global _CURRENT_TASK, _IN_PROCESS_CALLBACK
        tasks = list(tasks)
        if self.in_process or (self._auto and len(tasks) <= 1):  # a lone task needs no pool
            for i, task in enumerate(tasks):
                _CURRENT_TASK, _IN_PROCESS_CALLBACK = i, on_progress
                try:
                    result = fn(task)
                finally:
                    _CURRENT_TASK, _IN_PROCESS_CALLBACK = -1, None
                yield Completed(i, task, result)
            return
        yield from self._map_pool(fn, tasks, on_progress)

    def _map_pool(
        self,
        fn: Callable[[T], R],
        tasks: list[T],
        on_progress: Callable[[int, float], None] | None,
    ) -> Iterator[Completed[T, R]]:
        threads = self.threads_per_worker
        ctx = multiprocessing.get_context("spawn")
        reports = ctx.SimpleQueue() if on_progress is not None else None
        pool = ProcessPoolExecutor(
            max_workers=min(self._workers, len(tasks)),
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(threads, os.getpid(), reports),
        )

        def drain() -> None:
            while reports is not None and on_progress is not None and not reports.empty():
                with contextlib.suppress(queue.Empty, EOFError, OSError):
                    on_progress(*reports.get())

        try:
            futures: dict[Future, int] = {
                pool.submit(_run_limited, fn, task, threads, i): i for i, task in enumerate(tasks)
            }
            pending = set(futures)
            while pending:
                timeout = 0.2 if reports is not None else None
                done, pending = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
                drain()
                for fut in sorted(done, key=futures.__getitem__):
                    i = futures[fut]
                    yield Completed(i, tasks[i], fut.result())
        except BaseException:
            # an error, an interrupt or a consumer that stopped early: stop every worker now
            _terminate(pool)
            raise
        pool.shutdown(wait=True)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the worker processes at once.

    A task cut short leaves no half file when it writes through
    :func:`nasfm.io_utils.atomic_path` (at most a temporary file beside its target).
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError(
            "the Ray executor needs Ray: pip install 'nasfm[ray]' (or: pip install 'ray>=2.9')"
        ) from None
    return ray


class RayExecutor:
    """Tasks as Ray tasks of one CPU each, on a local Ray instance or a cluster.

    If Ray is already initialised in this process (``ray.init`` was called), that
    instance is used and left running. Otherwise :meth:`map` starts one (local, with
    ``workers`` CPUs, or connected to ``address``) and shuts it down when it ends.

    Args:
        address: a Ray cluster address (``"auto"``, ``"ray://host:10001"``), or None for
            a local instance.
        workers: CPUs of a local instance (default: every core); a cluster has its own.
    """

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1, got {workers}")
        self.address = address
        self._workers = workers

    @property
    def workers(self) -> int:
        return self._workers

    def __repr__(self) -> str:
        return f"RayExecutor(address={self.address!r}, workers={self._workers})"

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        on_progress: Callable[[int, float], None] | None = None,
    ) -> Iterator[Completed[T, R]]:
        ray = _import_ray()
        tasks = list(tasks)
        started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                kwargs["num_cpus"] = self._workers
            ray.init(address=self.address, **kwargs)
            started = True
        refs: dict[Any, int] = {}
        pending: list[Any] = []
        try:
            # the variables must be there before numba is imported: a worker's environment
            env = {"env_vars": _thread_env(1)}
            remote = ray.remote(num_cpus=1, max_retries=0, runtime_env=env)(_run_limited)
            refs = {remote.remote(fn, task, 1): i for i, task in enumerate(tasks)}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    yield Completed(i, tasks[i], ray.get(ref))
        finally:
            # Cancel only what has not finished: cancelling a task as it completes races
            # inside Ray (a RAY_CHECK in its task manager ends the driver).
            if pending:
                _, unfinished = ray.wait(pending, num_returns=len(pending), timeout=0)
                for ref in unfinished:
                    with contextlib.suppress(Exception):  # it may have ended meanwhile
                        ray.cancel(ref)
            if started:
                ray.shutdown()


class ExecutorKind(enum.StrEnum):
    """Which engine runs parallel work (a CLI choice)."""

    local = "local"
    ray = "ray"


#: Kind -> constructor taking ``workers`` (and, for Ray, ``address``).
EXECUTORS: dict[ExecutorKind, Callable[..., Executor]] = {
    ExecutorKind.local: lambda workers, address: LocalExecutor(workers),
    ExecutorKind.ray: lambda workers, address: RayExecutor(address, workers),
}


def make_executor(
    kind: str | ExecutorKind = ExecutorKind.local,
    workers: int | None = None,
    address: str | None = None,
) -> Executor:
    """An executor by name: ``"local"`` (processes of this machine) or ``"ray"``.

    Args:
        kind: ``"local"`` or ``"ray"``.
        workers: tasks at the same time (default: every core, ``os.cpu_count()``).
        address: the Ray cluster to connect to (``"ray"`` only; default a local instance).

    Raises:
        ValueError: an unknown kind, ``workers < 1``, or an address for ``"local"``.
    """
    try:
        kind = ExecutorKind(kind)
    except ValueError:
        known = ", ".join(k.value for k in ExecutorKind)
        raise ValueError(f"unknown executor {kind!r}: choose one of {known}") from None
    if address is not None and kind is not ExecutorKind.ray:
        raise ValueError("an address is for the Ray executor only: add --executor ray")
    return EXECUTORS[kind](workers, address)
