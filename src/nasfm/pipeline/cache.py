"""The pipeline's cache: a stage's JSON output keyed by its inputs, and its files by content.

A stage's output is stored as ``CACHE/<stage>-<key>.json``, where the key is a digest of the
stage's inputs and settings and of the package version; a stage that also writes files
records their sha256 beside it and is rebuilt when any of them changed or went missing.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .. import __version__
from ..io_utils import atomic_write_text

__all__ = ["cached_files", "cached_json", "file_digest", "is_cached"]


def _key(payload: Any) -> str:
    text = json.dumps({"version": __version__, "payload": payload}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _entry(cache: Path, stage: str, key: Any, suffix: str = "") -> Path:
    """A stage's cache entry for this key: ``CACHE/<stage>-<key digest><suffix>``."""
    return cache / f"{stage}-{_key(key)}{suffix}"


def cached_json(cache: Path, stage: str, key: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
    """Load the stage's JSON output if one with this key exists, else compute and store it.

    Returns:
        (the output, whether it came from the cache).
    """
    path = _entry(cache, stage, key, ".json")
    if path.exists():
        return json.loads(path.read_text()), True
    value = compute()
    atomic_write_text(path, json.dumps(value, default=float))
    return value, False


def is_cached(cache: Path, stage: str, key: Any) -> bool:
    """Whether :func:`cached_json` holds the stage's output for this key."""
    return _entry(cache, stage, key, ".json").exists()


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cached_files(
    cache: Path, stage: str, key: Any, compute: Callable[[], Any], files: Callable[[Any], Any]
) -> tuple[Any, bool]:
    """:func:`cached_json` for a stage that also writes files, validated by content.

    When the stage is computed, the sha256 of each of its files is recorded beside its
    JSON (``<stage>-<key>.sha256.json``); on reuse every file must still have that digest.
    A missing, truncated or altered file (or a missing record) rebuilds the stage.
    """
    record = _entry(cache, stage, key, ".sha256.json")
    out, hit = cached_json(cache, stage, key, compute)
    if hit:
        try:
            digests = json.loads(record.read_text())
            intact = all(digests.get(str(f)) == file_digest(f) for f in files(out))
        except (OSError, ValueError, AttributeError):
            intact = False
        if intact:
            return out, True
        _entry(cache, stage, key, ".json").unlink(missing_ok=True)
        out, hit = cached_json(cache, stage, key, compute)
    atomic_write_text(record, json.dumps({str(f): file_digest(f) for f in files(out)}))
    return out, hit
