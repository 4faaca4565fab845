"""How many threads a parallel numba kernel may use for a batch of a given size.

A parallel kernel over a handful of environments spends its time waking and
synchronising threads (badly so on a busy machine: 40x slower for one
environment), so small batches run on the calling thread alone.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import numba

__all__ = ["MIN_PARALLEL_ITEMS", "limit", "single_threaded", "threads_for"]

#: Below this many independent items a kernel runs single-threaded.
MIN_PARALLEL_ITEMS = 32

_ALL = numba.config.NUMBA_NUM_THREADS
_CAP = [_ALL]  # this process's share of the cores (a worker of a pool gets fewer)
_SET = threading.local()  # the count each Python thread last set here (numba's is per thread)


def _set(threads: int) -> None:
    # set_num_threads costs microseconds, a B = 1 controller step calls this several times
    if getattr(_SET, "threads", None) != threads:
        numba.set_num_threads(threads)
        _SET.threads = threads


def limit(threads: int) -> None:
    """Cap the numba threads every kernel of this process may use (a pool worker's share)."""
    _CAP[0] = max(1, min(int(threads), _ALL))
    numba.set_num_threads(_CAP[0])
    _SET.threads = _CAP[0]


def threads_for(items: int) -> None:
    """Set the numba thread count of the calling thread for a kernel over ``items`` items."""
    _set(1 if items < MIN_PARALLEL_ITEMS else _CAP[0])


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Every kernel on the calling thread runs on it alone inside; the count is restored after."""
    before = numba.get_num_threads()
    _set(1)
    try:
        yield
    finally:
        _set(before)
