"""A pipeline cache held in a dict, for tests of the stages that fly uncached rows first."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any


def memory_cache(store: dict) -> tuple[Callable, Callable[[str, Any], bool]]:
    """``(cached, missing)`` over ``store``: the pipeline's ``cached(stage, key, compute) ->
    (value, hit)`` and ``missing(stage, key)``."""

    def text(stage: str, key: Any) -> str:
        return stage + json.dumps(key, sort_keys=True, default=str)

    def cached(stage: str, key: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
        k = text(stage, key)
        hit = k in store
        if not hit:
            store[k] = compute()
        return store[k], hit

    def missing(stage: str, key: Any) -> bool:
        return text(stage, key) not in store

    return cached, missing
