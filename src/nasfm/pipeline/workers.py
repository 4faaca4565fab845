"""The pipeline's independent pieces not yet cached, run first in worker processes or Ray tasks.

A stage made of many independent pieces (a stage's policies, a DAgger run, a closed-loop or
study row) asks its cache which pieces are missing, runs those here first, in parallel, and
then walks all its pieces in order through the cache as before: the pieces run in workers
are stored then, the others read back. Each piece is one core's work (one-thread training,
small-batch flights), so the processes are what use the machine's cores. With the Ray
executor the pieces are Ray tasks, on a local instance or a cluster (whose workers must see
the run's folder: a shared file system).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..episodes.executor import Executor, ExecutorKind, LocalExecutor, make_executor

__all__ = ["in_workers", "run_executor"]

T = TypeVar("T")


def run_executor(workers: int, executor: str = "local") -> Executor:
    """The executor one run hands all its pieces to: for ``"local"``, ``workers`` processes
    kept from the first map that needs them to the run's end (:class:`~nasfm.episodes.
    executor.LocalExecutor` with ``keep_pool``; they die with this process), so a run starts
    its workers once, not once per stage."""
    kind = ExecutorKind(executor)
    if kind is ExecutorKind.local:
        return LocalExecutor(max(1, workers), keep_pool=True)
    return make_executor(kind, max(1, workers))


def in_workers(
    fn: Callable[[T], Any],
    tasks: Sequence[T],
    workers: int,
    executor: str = "local",
    pool: Executor | None = None,
) -> dict[int, Any]:
    """``{index: fn(task)}`` for every task, run in ``workers`` processes of this machine
    (``executor="local"``) or as Ray tasks (``"ray"``: the instance already started in this
    process, else a local one of ``workers`` CPUs).

    Empty when a pool would not help (fewer than two tasks, or fewer than two local workers):
    the caller then runs each piece in this process, through its cache. ``fn`` must be a
    top-level function and the tasks picklable. ``pool``: the executor to use (e.g. the
    run's, :func:`run_executor`) instead of a new one.
    """
    kind = ExecutorKind(executor)
    if len(tasks) < 2 or (kind is ExecutorKind.local and workers < 2):
        return {}
    pool = pool or make_executor(kind, max(1, workers))
    return {done.index: done.result for done in pool.map(fn, list(tasks))}
