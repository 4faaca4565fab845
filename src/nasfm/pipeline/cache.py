"""The pipeline's cache: a stage's JSON output keyed by its inputs, and its files by content.

A stage's output is stored as ``CACHE/<stage>-<key>.json``, where the key is a digest of the
stage's inputs and settings and of the package version. Every file the stage writes while it
is computed (through :func:`nasfm.io_utils.atomic_path`: datasets, models, episodes,
recordings, JSON) has its sha256 recorded beside it (``<stage>-<key>.sha256.json``), and so
has every file :func:`cached_files` is told the stage's output names.

An entry is only reused when it is intact: its JSON parses, its record parses, and every file
it recorded is still there with the same bytes. Anything else (a truncated JSON, a truncated
dataset, a model file written over, a missing record where one is needed) rebuilds the stage,
with one line on stderr naming the damaged file; a damaged entry is never reported cached.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NamedTuple

from .. import __version__
from ..io_utils import atomic_write_text, written_files

__all__ = ["cached_files", "cached_json", "damage", "file_digest", "is_cached"]

Files = Callable[[Any], Iterable[Any]]


def _key(payload: Any) -> str:
    text = json.dumps({"version": __version__, "payload": payload}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _entry(cache: Path, stage: str, key: Any, suffix: str = "") -> Path:
    """A stage's cache entry for this key: ``CACHE/<stage>-<key digest><suffix>``."""
    return cache / f"{stage}-{_key(key)}{suffix}"


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_json(path: Path) -> tuple[Any, str | None]:
    """(the parsed file, None), or (None, why it cannot be read)."""
    try:
        return json.loads(path.read_text(encoding="utf-8")), None
    except OSError as exc:
        return None, f"{path}: cannot be read ({exc.strerror or exc})"
    except (UnicodeDecodeError, ValueError) as exc:
        return None, f"{path}: damaged ({str(exc).splitlines()[0]})"


def _file_damage(file: str, digest: Any) -> str | None:
    """Why a recorded file is not the one recorded (None: it is)."""
    try:
        actual = file_digest(file)
    except FileNotFoundError:
        return f"{file}: missing"
    except OSError as exc:
        return f"{file}: cannot be read ({exc.strerror or exc})"
    if actual != digest:
        return f"{file}: damaged (its content is not what the stage wrote: truncated or changed)"
    return None


class _Found(NamedTuple):
    """What the cache holds for a key: ``there`` (an entry exists), its ``value`` when it is
    intact, else ``damage`` (why not, naming the first damaged file)."""

    there: bool
    value: Any = None
    damage: str | None = None


def _lookup(cache: Path, stage: str, key: Any, files: Files | None) -> _Found:
    """The stage's entry for this key, checked (module docstring)."""
    path = _entry(cache, stage, key, ".json")
    if not path.exists():
        return _Found(False)
    value, why = _read_json(path)
    if why is not None:
        return _Found(True, damage=why)
    record = _entry(cache, stage, key, ".sha256.json")
    digests: Any = {}
    if record.exists():
        digests, why = _read_json(record)
        if why is not None:
            return _Found(True, damage=why)
        if not isinstance(digests, dict):
            return _Found(True, damage=f"{record}: damaged (not a mapping of files to digests)")
    elif files is not None:
        return _Found(True, damage=f"{record}: missing (the digests of the stage's files)")
    if files is not None:
        try:
            named = [str(f) for f in files(value)]
        except (AttributeError, KeyError, TypeError) as exc:
            return _Found(True, damage=f"{path}: damaged (no {exc} in the stage's output)")
        for file in named:
            if file not in digests:
                return _Found(True, damage=f"{record}: damaged (no digest of {file})")
    for file, digest in digests.items():
        why = _file_damage(file, digest)
        if why is not None:
            return _Found(True, damage=why)
    return _Found(True, value)


def damage(cache: Path, stage: str, key: Any, files: Files | None = None) -> str | None:
    """Why the stage's entry for this key cannot be reused (a file named), or None when it is
    intact or absent."""
    return _lookup(cache, stage, key, files).damage


def _store(cache: Path, stage: str, key: Any, compute: Callable[[], Any],
           files: Files | None) -> Any:  # fmt: skip
    """Compute the stage, then write its JSON and the digests of every file it wrote."""
    with written_files() as wrote:
        value = compute()
    named = {str(f) for f in files(value)} if files is not None else set()
    # (another entry's JSON written inside this one is that entry's to check)
    recorded = {str(f) for f in wrote if f.parent != cache} | named
    record = _entry(cache, stage, key, ".sha256.json")
    if recorded:
        atomic_write_text(record, json.dumps({f: file_digest(f) for f in sorted(recorded)}))
    else:
        record.unlink(missing_ok=True)
    atomic_write_text(_entry(cache, stage, key, ".json"), json.dumps(value, default=float))
    return value


def _cached(cache: Path, stage: str, key: Any, compute: Callable[[], Any],
            files: Files | None) -> tuple[Any, bool]:  # fmt: skip
    found = _lookup(cache, stage, key, files)
    if found.there and found.damage is None:
        return found.value, True
    if found.damage is not None:
        print(f"warning: cache: {found.damage}: rebuilding {stage}", file=sys.stderr, flush=True)
    return _store(cache, stage, key, compute, files), False


def cached_json(cache: Path, stage: str, key: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
    """Load the stage's JSON output if an intact one with this key exists, else compute and
    store it (module docstring: what intact means, and the line a damaged entry gives).

    Returns:
        (the output, whether it came from the cache).
    """
    return _cached(cache, stage, key, compute, None)


def is_cached(cache: Path, stage: str, key: Any) -> bool:
    """Whether :func:`cached_json` would reuse the stage's output for this key (an entry that
    is there but damaged is not cached)."""
    found = _lookup(cache, stage, key, None)
    return found.there and found.damage is None


def cached_files(
    cache: Path, stage: str, key: Any, compute: Callable[[], Any], files: Files
) -> tuple[Any, bool]:
    """:func:`cached_json` for a stage whose output names files (``files(output)``): those
    must be recorded and intact too, or the stage is rebuilt."""
    return _cached(cache, stage, key, compute, files)
