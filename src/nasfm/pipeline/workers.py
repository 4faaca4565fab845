"""The pipeline's independent pieces not yet cached, run first in worker processes.

A stage made of many independent pieces (a stage's policies, a DAgger run, a closed-loop or
study row) asks its cache which pieces are missing, runs those here first, in parallel, and
then walks all its pieces in order through the cache as before: the pieces run in workers
are stored then, the others read back. Each piece is one core's work (one-thread training,
small-batch flights), so the processes are what use the machine's cores.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..episodes.executor import LocalExecutor

__all__ = ["in_workers"]

T = TypeVar("T")


def in_workers(fn: Callable[[T], Any], tasks: Sequence[T], workers: int) -> dict[int, Any]:
    """``{index: fn(task)}`` for every task, run in ``workers`` processes of this machine.

    Empty when a pool would not help (fewer than two workers or two tasks): the caller then
    runs each piece in this process, through its cache. ``fn`` must be a top-level function
    and the tasks picklable.
    """
    if workers < 2 or len(tasks) < 2:
        return {}
    return {done.index: done.result for done in LocalExecutor(workers).map(fn, list(tasks))}
