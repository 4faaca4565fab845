"""Several ``record`` runs and one output folder: a lock, claims, and a shared manifest.

Two runs into one folder must never mix their files. Each run:

1. takes the folder lock (``<folder>/.nasfm.lock``, ``fcntl.flock``; held only for short
   critical sections: reading and writing the manifest, registering a claim);
2. registers a *claim* on the indices it will record: ``<folder>/.claims/<pid>-<n>.json``,
   locked (``flock``) by the run for as long as it lives. A claim whose file nobody holds
   locked is stale (its run died) and is removed. A run whose indices overlap a live claim
   stops with one line naming the other run's pid;
3. rewrites the manifest only under the folder lock, by read-modify-write: entries of
   other runs (other ranges) written meanwhile are kept.

The lock is advisory (POSIX ``flock``); other systems run without it.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locking
    fcntl = None  # type: ignore[assignment]

__all__ = ["Claim", "FolderBusyError", "folder_lock"]

LOCK_NAME = ".nasfm.lock"
CLAIMS = ".claims"
_counter = itertools.count()


class FolderBusyError(ValueError):
    """Another live run records the same episodes into the folder."""


@contextlib.contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold the folder's lock (blocking) for the block."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_NAME, "a+") as f:
        if fcntl is not None:
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(f, fcntl.LOCK_UN)


def _held(path: Path) -> bool:
    """Whether a live run holds the claim file locked."""
    if fcntl is None:
        return False
    try:
        with open(path) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False
    except FileNotFoundError:
        return False


class Claim:
    """The indices a run records into a folder; call under :func:`folder_lock`.

    Raises:
        FolderBusyError: a live run's claim overlaps (one line: folder, indices, pid).
    """

    def __init__(self, folder: Path, env_type: str, indices: Iterable[int]) -> None:
        self.folder = folder
        self.indices = sorted(set(indices))
        claims = folder / CLAIMS
        claims.mkdir(parents=True, exist_ok=True)
        mine = set(self.indices)
        for path in sorted(claims.glob("*.json")):
            if not _held(path):
                path.unlink(missing_ok=True)  # its run is gone
                continue
            try:
                other = json.loads(path.read_text())
                overlap = sorted(mine & set(other["indices"])) if other["type"] == env_type else []
            except (OSError, ValueError, KeyError, TypeError):
                overlap = []
            if overlap:
                raise FolderBusyError(
                    f"{folder}: another nasfm record (pid {other.get('pid')}) is recording "
                    f"{env_type} {overlap[0]}…{overlap[-1]} into it: wait for it to end, "
                    "or record into another folder"
                )
        self.path = claims / f"{os.getpid()}-{next(_counter)}.json"
        self._file = open(self.path, "w")  # noqa: SIM115 - held open for the run's life
        if fcntl is not None:
            fcntl.flock(self._file, fcntl.LOCK_EX)
        self._file.write(
            json.dumps({"pid": os.getpid(), "type": env_type, "indices": self.indices})
        )
        self._file.flush()

    def release(self) -> None:
        """Drop the claim (its file is removed)."""
        with contextlib.suppress(OSError):
            self.path.unlink()
        self._file.close()
