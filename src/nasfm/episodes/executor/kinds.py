"""Executors by name (a CLI choice): :class:`ExecutorKind` and :func:`make_executor`."""

from __future__ import annotations

import enum
from collections.abc import Callable

from .base import Executor
from .processes import LocalExecutor
from .ray_tasks import RayExecutor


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
