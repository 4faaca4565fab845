"""Tasks as Ray tasks (:class:`RayExecutor`), on a local Ray instance or a cluster."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any

from .base import Completed, ProgressCallback, R, T, _as_completed, _BaseExecutor
from .in_worker import _run_limited, _thread_env


def _import_ray() -> Any:
    try:
        import ray  # the optional extra nasfm[ray]: imported only when a Ray executor runs
    except ImportError:
        raise ImportError(
            "the Ray executor needs Ray: pip install 'nasfm[ray]' (or: pip install 'ray>=2.9')"
        ) from None
    return ray


class RayExecutor(_BaseExecutor):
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
        super().__init__(workers)
        self.address = address

    def __repr__(self) -> str:
        return f"RayExecutor(address={self.address!r}, workers={self._workers})"

    def _map(
        self, fn: Callable[[T], R], tasks: list[T], on_progress: ProgressCallback | None
    ) -> Iterator[Completed[T, R]]:
        ray = _import_ray()
        started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                kwargs["num_cpus"] = self._workers
            ray.init(address=self.address, **kwargs)
            started = True
        pending: list[Any] = []  # what has not finished: cancelled if the map stops early
        try:
            # the variables must be there before numba is imported: a worker's environment
            env = {"env_vars": _thread_env(1)}
            remote = ray.remote(num_cpus=1, max_retries=0, runtime_env=env)(_run_limited)
            refs = {remote.remote(fn, task, 1): i for i, task in enumerate(tasks)}
            wait_one = functools.partial(ray.wait, num_returns=1)
            yield from _as_completed(tasks, refs, wait_one, ray.get, pending)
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
