"""Tasks in processes of this machine (:class:`LocalExecutor`), or one by one in this one."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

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
        keep_pool: keep the worker processes between :meth:`map` calls (started when a map
            first needs them, ended by :meth:`close`, at the end of a ``with`` block or when
            this process ends), so a run of many maps starts its workers once and each
            worker keeps its imports, compiled kernels and read models. An error in a map
            ends them; the next map starts new ones.
    """

    def __init__(
        self,
        workers: int | None = None,
        threads_per_worker: int | None = None,
        in_process: bool | None = None,
        keep_pool: bool = False,
    ) -> None:
        super().__init__(workers)
        if threads_per_worker is not None and threads_per_worker < 1:
            raise ValueError(f"threads_per_worker must be ≥ 1, got {threads_per_worker}")
        workers = self._workers
        self.threads_per_worker = threads_per_worker or max(1, default_workers() // workers)
        self.in_process = workers == 1 if in_process is None else bool(in_process)
        self._auto = in_process is None
        self.keep_pool = bool(keep_pool)
        self._kept: tuple[ProcessPoolExecutor, Any] | None = None
        #: Worker pools started so far (a kept pool counts once).
        self.pools_started = 0

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the kept worker processes, if any (they finish their tasks first)."""
        kept, self._kept = self._kept, None
        if kept is not None:
            kept[0].shutdown(wait=True)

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

    def _start(self, workers: int, progress: bool) -> tuple[ProcessPoolExecutor, Any]:
        """A spawn pool of ``workers`` processes (started on demand) and its progress queue."""
        ctx = multiprocessing.get_context("spawn")
        reports = ctx.SimpleQueue() if progress else None
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(self.threads_per_worker, os.getpid(), reports),
        )
        self.pools_started += 1
        return pool, reports

    def _pool(self, tasks: int, progress: bool) -> tuple[ProcessPoolExecutor, Any]:
        if not self.keep_pool:
            return self._start(min(self._workers, tasks), progress)
        if self._kept is None:  # a kept pool always has a queue: any later map may report
            self._kept = self._start(self._workers, True)
        _drain(self._kept[1], None)  # reports a map cut short left behind
        return self._kept

    def _map_pool(
        self, fn: Callable[[T], R], tasks: list[T], on_progress: ProgressCallback | None
    ) -> Iterator[Completed[T, R]]:
        threads = self.threads_per_worker
        pool, reports = self._pool(len(tasks), on_progress is not None)

        def wait_some(pending: list[Future]) -> tuple[set[Future], set[Future]]:
            timeout = 0.2 if reports is not None else None
            done, rest = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
            _drain(reports, on_progress)
            return done, rest

        try:
            futures: dict[Future, int] = {
                pool.submit(_run_limited, fn, task, threads, i): i for i, task in enumerate(tasks)
            }
            yield from _as_completed(tasks, futures, wait_some, Future.result, [])
        except BaseException:
            # an error, an interrupt or a consumer that stopped early: stop every worker now
            if self._kept is not None and self._kept[0] is pool:
                self._kept = None
            _terminate(pool)
            raise
        if not self.keep_pool:
            pool.shutdown(wait=True)


def _drain(reports: Any, on_progress: ProgressCallback | None) -> None:
    """Hand the progress reports waiting in ``reports`` to ``on_progress`` (None: drop them)."""
    while reports is not None and not reports.empty():
        with contextlib.suppress(queue.Empty, EOFError, OSError):
            item = reports.get()
            if on_progress is not None:
                on_progress(*item)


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
