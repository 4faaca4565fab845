"""Tasks in processes of this machine (:class:`LocalExecutor`), or one by one in this one."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from .base import Completed, ProgressCallback, R, T, _as_completed, _BaseExecutor, default_workers
from .in_worker import _init_worker, _run_in_process, _run_limited


class LocalExecutor(_BaseExecutor):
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
        super().__init__(workers)
        if threads_per_worker is not None and threads_per_worker < 1:
            raise ValueError(f"threads_per_worker must be ≥ 1, got {threads_per_worker}")
        workers = self._workers
        self.threads_per_worker = threads_per_worker or max(1, default_workers() // workers)
        self.in_process = workers == 1 if in_process is None else bool(in_process)
        self._auto = in_process is None

    def __repr__(self) -> str:
        return f"LocalExecutor(workers={self._workers})"

    def _map(
        self, fn: Callable[[T], R], tasks: list[T], on_progress: ProgressCallback | None
    ) -> Iterator[Completed[T, R]]:
        if self.in_process or (self._auto and len(tasks) <= 1):  # a lone task needs no pool
            for i, task in enumerate(tasks):
                yield Completed(i, task, _run_in_process(fn, task, i, on_progress))
            return
        yield from self._map_pool(fn, tasks, on_progress)

    def _map_pool(
        self, fn: Callable[[T], R], tasks: list[T], on_progress: ProgressCallback | None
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

        def wait_some(pending: list[Future]) -> tuple[set[Future], set[Future]]:
            timeout = 0.2 if reports is not None else None
            done, rest = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
            while reports is not None and on_progress is not None and not reports.empty():
                with contextlib.suppress(queue.Empty, EOFError, OSError):
                    on_progress(*reports.get())
            return done, rest

        try:
            futures: dict[Future, int] = {
                pool.submit(_run_limited, fn, task, threads, i): i for i, task in enumerate(tasks)
            }
            yield from _as_completed(tasks, futures, wait_some, Future.result, [])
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
