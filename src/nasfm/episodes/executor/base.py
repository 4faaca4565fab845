"""The executor interface (:class:`Executor`, :class:`Completed`) and what both executors share."""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from typing import Generic, NamedTuple, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")
H = TypeVar("H", bound=Hashable)

#: ``on_progress(index, amount)``: the parent hears that task ``index`` advanced by ``amount``.
ProgressCallback = Callable[[int, float], None]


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
        self, fn: Callable[[T], R], tasks: Sequence[T], on_progress: ProgressCallback | None = None
    ) -> Iterator[Completed[T, R]]:
        """Run ``fn(task)`` for every task; yield a :class:`Completed` as each one ends.

        The first task that raises stops the map: tasks not yet started are
        cancelled and the exception is raised from the iterator. ``on_progress(index,
        amount)`` hears the :func:`~nasfm.episodes.executor.report_progress` calls of the
        tasks, where supported.
        """
        ...


def default_workers() -> int:
    """All the cores of this machine (``os.cpu_count()``, at least 1)."""
    return max(1, os.cpu_count() or 1)


class _BaseExecutor:
    """What both executors share: a checked number of workers, and :meth:`map` taking a list.

    A subclass runs the tasks in ``_map(fn, tasks, on_progress)``, a generator.
    """

    def __init__(self, workers: int | None) -> None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1, got {workers}")
        self._workers = workers

    @property
    def workers(self) -> int:
        return self._workers

    def map(
        self, fn: Callable[[T], R], tasks: Sequence[T], on_progress: ProgressCallback | None = None
    ) -> Iterator[Completed[T, R]]:
        """See :meth:`Executor.map`."""
        yield from self._map(fn, list(tasks), on_progress)

    def _map(
        self, fn: Callable[[T], R], tasks: list[T], on_progress: ProgressCallback | None
    ) -> Iterator[Completed[T, R]]:
        raise NotImplementedError


def _as_completed(
    tasks: list[T],
    index: dict[H, int],
    wait_some: Callable[[list[H]], tuple[Iterable[H], Iterable[H]]],
    result: Callable[[H], R],
    pending: list[H],
) -> Iterator[Completed[T, R]]:
    """Yield a :class:`Completed` for each submitted task as it finishes.

    Args:
        tasks: the task list.
        index: each submitted task's handle (a future, a Ray reference) -> its position.
        wait_some: ``pending -> (done, not done)``, once at least one has finished.
        result: a finished handle's result (raises the task's exception).
        pending: filled with the handles not finished yet, and kept so while this runs,
            for the caller's clean-up when the map stops early.

    Tasks that finish together are yielded in task order.
    """
    pending[:] = list(index)
    while pending:
        done, rest = wait_some(pending)
        pending[:] = rest
        for handle in sorted(done, key=index.__getitem__):
            i = index[handle]
            yield Completed(i, tasks[i], result(handle))
