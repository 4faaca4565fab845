"""Writing files so that an interrupted run never leaves a half file."""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "MAX_NAME_BYTES",
    "OutputPathError",
    "atomic_path",
    "atomic_write_text",
    "check_output",
    "file_sha256",
    "safe_child",
    "written_files",
]

#: The longest file name (bytes, UTF-8) most file systems take; the temporary name of
#: :func:`atomic_path` adds 14 more.
MAX_NAME_BYTES = 255 - 14


class OutputPathError(ValueError):
    """An output path that cannot be written (a folder in its place, a file above it)."""


def check_output(path: str | os.PathLike[str], folder: bool = False) -> Path:
    """Refuse, before any work, an output that could not be written.

    Args:
        path: the file (or, with ``folder``, the folder) to write; it may not exist yet.
        folder: ``path`` is a folder to write into (else a file to replace).

    Raises:
        OutputPathError: ``"<path>: is a folder ..."`` for a file output that is an existing
            folder, ``"<path>: is a file ..."`` for a folder output that is a file, or
            ``"<path>: <parent> is a file, not a folder"`` when something above it is a file.
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise OutputPathError(f"{path}: is a file, not a folder: give a folder for the output")
    if not folder and path.is_dir():
        raise OutputPathError(f"{path}: is a folder: give a file name for the output")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{path}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK):
                raise OutputPathError(f"{path}: cannot write into {parent} (permission denied)")
            break
    return path


def safe_child(folder: str | os.PathLike[str], name: str, what: str, suffix: str = "") -> Path:
    """``folder / (name + suffix)``, refused unless it is a file directly inside ``folder``.

    Every name that becomes a path (a scene, an environment, an episode, a model, a stage
    read from a file) goes through here, so that a name such as ``../../victim`` or
    ``/etc/x`` never writes outside the folder it is meant for.

    Args:
        folder: the folder the file belongs in.
        name: the name from the user or from a file (without ``suffix``).
        what: what the name is, for the message (``"--scene"``, ``"<file>: scene"``).
        suffix: appended to ``name`` (``".parquet"``).

    Raises:
        OutputPathError: ``"<what>: '<name>' ...: give a plain name"``: empty, ``.`` or
            ``..``, holding a ``/``, a ``\\`` or a NUL, or longer than
            :data:`MAX_NAME_BYTES` with its suffix.
    """
    file = f"{name}{suffix}"
    if not name or name in (".", "..") or any(c in name for c in ("/", "\\", "\0")):
        raise OutputPathError(
            f"{what}: {name!r} would not be a file inside {folder}: give a plain name "
            "(no '/', '\\', '..' or absolute path)"
        )
    if len(file.encode("utf-8", errors="surrogateescape")) > MAX_NAME_BYTES:
        raise OutputPathError(
            f"{what}: {name[:40]!r}... makes a file name longer than {MAX_NAME_BYTES} bytes"
        )
    return Path(folder) / file


_UMASK = os.umask(0)
os.umask(_UMASK)


#: The lists :func:`written_files` blocks collect into (innermost last).
_WRITTEN: contextvars.ContextVar[tuple[list[Path], ...]] = contextvars.ContextVar(
    "nasfm_written", default=()
)


@contextlib.contextmanager
def written_files() -> Iterator[list[Path]]:
    """Collect the path of every file :func:`atomic_path` completes in this block (this
    thread), in order; a block inside another adds its files to both lists."""
    mine: list[Path] = []
    token = _WRITTEN.set((*_WRITTEN.get(), mine))
    try:
        yield mine
    finally:
        _WRITTEN.reset(token)


def _named_for(exc: OSError, tmp: str, path: Path) -> OSError:
    """``exc`` naming ``path`` where it names the temporary file (the one line a user reads
    must name the file they asked for, not ``.NAME.xxxx.tmp``)."""
    if exc.filename != tmp or exc.errno is None:
        return exc
    named = type(exc)(exc.errno, exc.strerror or str(exc), str(path))
    named.__cause__ = exc
    return named


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The temporary file is removed if the block raises, so ``path`` is either the
    complete new file or untouched. An ``OSError`` about the temporary file (a folder in
    ``path``'s place, a full disk) is raised naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it private: give the usual permissions
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        named = _named_for(exc, tmp, path)
        if named is exc:
            raise
        raise named from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    for collected in _WRITTEN.get():
        collected.append(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes (what ``sha256sum`` prints)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
