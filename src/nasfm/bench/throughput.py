"""Batched inference: samples per second of the policy, per path and thread count."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch

from ..learn.fastmlp import FastModel
from ..learn.models import Model

__all__ = ["batched_throughput"]


@contextlib.contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    prev = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


@contextlib.contextmanager
def _blas_threads(n: int | None) -> Iterator[None]:
    """Limit numpy's BLAS threads (threadpoolctl ships with scikit-learn; skipped if absent)."""
    try:
        from threadpoolctl import threadpool_limits  # ships with scikit-learn (learn extra)
    except ImportError:  # pragma: no cover - scikit-learn depends on it
        yield
        return
    with threadpool_limits(limits=n):
        yield


def _rate(fn: Callable[[], Any], samples: int, repeat: int) -> float:
    """Samples per second of ``fn`` (best of ``repeat`` after one warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return samples / best


def batched_throughput(
    policy: Model, batch: int = 65_536, repeat: int = 5, seed: int = 0
) -> dict[str, Any]:
    """Samples per second of the policy on large batches, per path (see the module notes).

    Returns:
        ``{path: {"samples_per_s", "threads", "by_threads"}}`` for the paths ``torch_module``
        (absent for a model without a torch module), ``model_predict``, ``numpy32``,
        ``numpy64``.
    """
    rng = np.random.default_rng(seed)
    std = policy.standardisation
    X = std.x_mean + std.x_std * rng.normal(size=(batch, len(policy.feature_names)))
    fast64, fast32 = FastModel(policy), FastModel(policy, np.float32)
    X32 = X.astype(np.float32)
    paths: dict[str, tuple[Callable[[], Any], Callable[[int | None], Any]]] = {}
    if policy.module is not None:
        module = policy.module.eval()
        xs = torch.from_numpy(std.x(X).astype(np.float32))

        def torch_module() -> Any:
            with torch.inference_mode():
                return module(xs)

        paths["torch_module"] = (torch_module, _torch_threads)
    paths["model_predict"] = (lambda: policy.predict(X), _torch_threads)
    paths["numpy32"] = (lambda: fast32.predict(X32), _blas_threads)
    paths["numpy64"] = (lambda: fast64.predict(X), _blas_threads)
    out: dict[str, Any] = {}
    default = torch.get_num_threads()
    for name, (fn, limit) in paths.items():
        by: dict[str, float] = {}
        for threads in sorted({1, default}):
            with limit(threads):
                by[str(threads)] = _rate(fn, batch, repeat)
        best = max(by, key=by.__getitem__)
        out[name] = {"samples_per_s": by[best], "threads": int(best), "by_threads": by}
    return out
