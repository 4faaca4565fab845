"""The stage runner: every cached piece of ``nasfm reproduce``, fanned out to worker processes
(or Ray tasks).

A pipeline stage made of independent pieces (a stage's policies, each DAgger run, each
closed-loop and study row) hands them to :meth:`Runner.run` as :class:`Piece` values. The
runner asks the cache which pieces are missing, computes those first in worker processes (each
is one core's work: one-thread training, small-batch flights; with ``executor="ray"`` they are
Ray tasks, on this machine or a cluster), then runs every piece in order
in this process, where each reads its output back from the cache. So the outputs come back in
order, a rerun takes every piece from the cache, an interrupted run resumes with the pieces
that are missing, and the choice of where pieces run is made here, once, for all of them.

A piece's ``compute(log)`` caches its own output (:func:`.cache.cached_json`,
:func:`.cache.cached_files`) under its ``stage`` and ``key``: that is what makes the second,
in-order run a read; ``log`` is the runner's in this process and ``print`` in a worker. It
must be picklable — a top-level function, or a :func:`functools.partial` of one over plain
data — so that a worker process can run it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from ..episodes.executor import Executor
from .cache import cached_json, is_cached
from .workers import in_workers, run_executor

__all__ = ["Piece", "Runner"]


Log = Callable[[str], None]


class Piece(NamedTuple):
    """One independent, cached piece of a stage.

    Attributes:
        stage: its cache entry's name (``CACHE/<stage>-<key digest>.json``).
        key: what its output depends on.
        compute: ``compute(log)`` computes the output and caches it under ``stage`` and
            ``key`` (picklable).
    """

    stage: str
    key: Any
    compute: Callable[[Log], Any]


def _call(compute: Callable[[Log], Any]) -> None:
    """A piece in a worker process (top level, picklable): its output goes to the cache."""
    compute(print)


@dataclass(frozen=True)
class Runner:
    """Where a run's pieces are cached and how many run at once.

    Attributes:
        cache: the cache folder (``OUT/cache``).
        workers: worker processes for the pieces not yet cached (1: every piece runs in this
            process); with Ray, the CPUs of the local instance it starts.
        log: one line per event.
        executor: ``"local"`` (processes of this machine) or ``"ray"`` (Ray tasks; the
            instance already started in this process, else a local one).

    The runner holds one executor for all its :meth:`run` calls, made when a first call
    has pieces to compute: its worker processes start then and are kept to the end of the
    run (:meth:`close`, or the end of this process; they die with it).
    """

    cache: Path
    workers: int = 1
    log: Callable[[str], None] = print
    executor: str = "local"
    _held: dict[str, Executor] = field(default_factory=dict, init=False, repr=False, compare=False)

    def pool(self) -> Executor:
        """The executor of this runner's pieces (made on first use, then kept)."""
        if "pool" not in self._held:
            self._held["pool"] = run_executor(self.workers, self.executor)
        return self._held["pool"]

    def close(self) -> None:
        """End the runner's worker processes (a later :meth:`run` starts new ones)."""
        held = self._held.pop("pool", None)
        close = getattr(held, "close", None)
        if close is not None:
            close()

    def cached(self, stage: str, key: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
        """A single piece's output through the cache: (the output, whether it was cached)."""
        return cached_json(self.cache, stage, key, compute)

    def missing(self, piece: Piece) -> bool:
        """Whether the cache holds no output of ``piece`` yet."""
        return not is_cached(self.cache, piece.stage, piece.key)

    def run(self, pieces: Sequence[Piece]) -> list[Any]:
        """Every piece's output, in order: the pieces not yet cached first, in worker
        processes or Ray tasks (where there are two or more of them, and of the local
        workers), then every piece
        here, in order, each reading its output back from the cache."""
        todo = [p.compute for p in pieces if self.missing(p)]
        if len(todo) >= 2 and (self.workers >= 2 or self.executor != "local"):  # else: here
            in_workers(_call, todo, self.workers, self.executor, self.pool())
        return [p.compute(self.log) for p in pieces]
