"""Reading files a user hands us: every bad file becomes ONE line, ``"<file>: <where>: <why>"``.

The readers of environment files (:mod:`nasfm.world.spec`), episodes
(:mod:`nasfm.episodes.store`), datasets and model files (:mod:`nasfm.learn`)
build on these checks, which run before anything large is allocated:

- :func:`read_text`: the size of the file against a documented maximum (from
  ``stat``, before reading), binary content (NUL bytes), text that is not UTF-8
  (UTF-16 with or without its byte-order mark, Latin-1 bytes), each named with
  the line where it starts;
- :func:`read_npz`: a NumPy ``.npz`` archive (datasets, model files) without pickle,
  its size and the unpacked size of its members checked before anything is
  decompressed (a zip bomb is refused from the archive's directory);
  :func:`read_tagged_npz` also checks the format and version in its JSON metadata;
- :func:`validate`: a parsed mapping as a pydantic model, the first error as one line
  (``field.sub[2]: reason, got VALUE``);
- :func:`load_yaml`: YAML with libyaml's C parser (when present), refusing
  aliases (``*name``: billion-laughs bombs expand through them), duplicate keys
  (YAML lets the last one win silently), tags of other types and nesting deeper
  than :data:`MAX_YAML_DEPTH`; ``1e9`` is read as a number (as YAML 1.2 does).

Every error is an :class:`InputError` (a :class:`ValueError`): the command-line
layer prints its message as one line and exits with status 1.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ValidationError

__all__ = [
    "MAX_YAML_DEPTH",
    "InputError",
    "check_file",
    "load_yaml",
    "read_npz",
    "read_tagged_npz",
    "read_text",
    "validate",
    "validation_message",
]

#: Deepest nesting of YAML collections accepted (an environment file needs 4).
MAX_YAML_DEPTH = 32

_CParser = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class InputError(ValueError):
    """A file a user gave that cannot be used; the message is one line naming the file."""


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n:,} bytes"


def check_file(
    path: str | os.PathLike[str], max_bytes: int, error: type[InputError] = InputError
) -> int:
    """Check that ``path`` is a readable regular file of at most ``max_bytes``; return its size.

    Raises:
        InputError (or ``error``): no such file, a folder, or larger than ``max_bytes``.
    """
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if path.is_dir():
        raise error(f"{path}: is a folder, not a file")
    if st.st_size > max_bytes:
        raise error(
            f"{path}: file of {_mb(st.st_size)} is larger than the maximum {_mb(max_bytes)}"
        )
    return st.st_size


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def read_text(
    path: str | os.PathLike[str], max_bytes: int, error: type[InputError] = InputError
) -> str:
    """The UTF-8 text of a file of at most ``max_bytes`` (a UTF-8 byte-order mark is dropped).

    Raises:
        InputError (or ``error``): ``"<path>: <reason>"`` for a missing or unreadable file,
            one above the size limit, binary content or text in another encoding.
    """
    path = Path(path)
    check_file(path, max_bytes, error)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:  # grew since stat
        raise error(f"{path}: file is larger than the maximum {_mb(max_bytes)}")
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise error(f"{path}: line 1: text is UTF-16, not UTF-8: save the file as UTF-8")
    nul = data.find(b"\x00")
    if nul >= 0:
        utf16 = nul in (0, 1) and data[1::2].count(0) > len(data) // 4
        what = "text is UTF-16, not UTF-8: save the file as UTF-8" if utf16 else "binary data"
        raise error(f"{path}: line {_line_of(data, nul)}: {what} (a NUL byte)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        byte = data[exc.start]
        raise error(
            f"{path}: line {_line_of(data, exc.start)}: byte 0x{byte:02X} is not UTF-8 "
            "(Latin-1 or binary?): save the file as UTF-8"
        ) from None
    return text.removeprefix("\ufeff")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def read_npz(
    path: str | os.PathLike[str],
    max_bytes: int,
    max_unpacked: int,
    what: str,
    error: type[InputError] = InputError,
) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` archive (no pickle), after checking its sizes.

    Args:
        path: the archive.
        max_bytes: largest file accepted, bytes.
        max_unpacked: largest total size of its members once unpacked, bytes.
        what: what the file should be, for messages (``"NASFM model file"``).
        error: the exception raised.

    Raises:
        InputError (or ``error``): ``"<path>: <reason>"``.
    """
    path = Path(path)
    check_file(path, max_bytes, error)
    try:
        with zipfile.ZipFile(path) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
    except (zipfile.BadZipFile, EOFError, ValueError) as exc:
        raise error(f"{path}: not a {what} ({_first_line(exc)})") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or _first_line(exc)}") from None
    if unpacked > max_unpacked:
        raise error(
            f"{path}: unpacks to {_mb(unpacked)}, more than the maximum {_mb(max_unpacked)}"
        )
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (zipfile.BadZipFile, EOFError, ValueError, KeyError) as exc:
        raise error(f"{path}: not a {what} ({_first_line(exc)})") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or _first_line(exc)}") from None


class _StrictLoader(_CParser):  # type: ignore[misc, valid-type]
    """Safe YAML (C parser) that refuses aliases, duplicate keys and deep nesting."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        if node in self.constructed_objects or node in self.recursive_objects:
            raise _Refused(node, "aliases (*name) are not accepted: write the value out")
        if isinstance(node, yaml.CollectionNode):
            self._depth += 1
            try:
                if self._depth > MAX_YAML_DEPTH:
                    raise _Refused(node, f"nested deeper than {MAX_YAML_DEPTH} levels")
                return super().construct_object(node, deep=True)
            finally:
                self._depth -= 1
        return super().construct_object(node, deep)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[tuple[str, str]] = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    raise _Refused(key_node, "merge keys (<<) are not accepted")
                if isinstance(key_node, yaml.ScalarNode):
                    key = (key_node.tag, key_node.value)
                    if key in seen:
                        raise _Refused(key_node, f"duplicate key {key_node.value!r}")
                    seen.add(key)
        return super().construct_mapping(node, deep=True)


# YAML 1.2 floats without a dot (1e9, 2E-3), which YAML 1.1 reads as strings
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


class _Refused(yaml.YAMLError):
    def __init__(self, node: Any, reason: str) -> None:
        super().__init__(reason)
        self.problem_mark = node.start_mark
        self.reason = reason


def load_yaml(text: str, source: str, error: type[InputError] = InputError) -> Any:
    """Parse YAML text safely (see the module docstring).

    Raises:
        InputError (or ``error``): ``"<source>: line N: <reason>"``.
    """
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except _Refused as exc:
        raise error(f"{source}: line {exc.problem_mark.line + 1}: {exc.reason}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "(parse)"
        problem = getattr(exc, "problem", None)
        detail = f" ({problem})" if problem else ""
        raise error(f"{source}: {where}: not valid YAML{detail}") from None
    except RecursionError:
        raise error(f"{source}: nested too deeply") from None


def read_tagged_npz(
    path: str | os.PathLike[str],
    max_bytes: int,
    what: str,
    fmt: str,
    version: int,
    error: type[InputError] = InputError,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """An ``.npz`` file of ours: its arrays and its JSON ``metadata`` of the right format.

    Args:
        path: the archive (read with :func:`read_npz`, at most ``max_bytes`` each way).
        max_bytes: largest file and unpacked size accepted, bytes.
        what: the kind of file, for messages (``"model"``: "not a NASFM model file").
        fmt: the ``format`` the metadata must name.
        version: the ``version`` the metadata must have.
        error: the exception raised.

    Raises:
        InputError (or ``error``): ``"<path>: <reason>"``.
    """
    arrays = read_npz(path, max_bytes, max_bytes, f"NASFM {what} file", error)
    if "metadata" not in arrays:
        raise error(f"{path}: not a NASFM {what} file (no metadata)")
    try:
        meta = json.loads(str(arrays["metadata"]))
    except json.JSONDecodeError:
        raise error(f"{path}: metadata is not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise error(f"{path}: not a NASFM {what} file (format is not {fmt!r})")
    if meta.get("version") != version:
        raise error(
            f"{path}: {what} version {meta.get('version')!r} is not supported "
            f"(this nasfm reads version {version})"
        )
    return arrays, meta


# ----------------------------------------------------------------------------- validation


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


#: pydantic error types whose message gains the value given (``radius: ... number, got True``).
_SHOW_INPUT = {
    "float_type", "int_type", "bool_type", "string_type", "tuple_type", "list_type",
    "dict_type", "model_type", "greater_than", "greater_than_equal", "less_than",
    "less_than_equal", "too_short", "too_long",
}  # fmt: skip


def _short(value: Any) -> str:
    """A short repr of a value for a one-line message (lists by their length)."""
    if isinstance(value, list | tuple) and len(value) > 4:
        return f"{len(value)} items"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def validation_message(exc: ValidationError) -> str:
    """The first error of a pydantic validation as ``field.sub[2]: reason`` (one line)."""
    err = exc.errors()[0]
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "missing field"
    elif err["type"] in _SHOW_INPUT:
        msg += f", got {_short(err.get('input'))}"
    path = _field_path(loc)
    if not loc:
        return msg
    head, sep, _ = msg.partition(":")
    if sep and head.replace("_", "").replace(".", "").isalnum() and " " not in head:
        # a model-level check names its own field first: join it to the path
        return f"{path}.{msg}"
    return f"{path}: {msg}"


M = TypeVar("M", bound=BaseModel)


def validate(
    model: type[M],
    data: Any,
    source: str,
    error: type[InputError] = InputError,
    empty_ok: bool = False,
) -> M:
    """Validate a parsed mapping (YAML) as ``model``.

    Args:
        model: the pydantic model.
        data: the parsed document.
        source: the file name for the message.
        error: the error class raised.
        empty_ok: an empty document is the model's defaults.

    Raises:
        InputError (or ``error``): ``"<source>: <field>: <reason>"``.
    """
    if data is None and empty_ok:
        data = {}
    if not isinstance(data, dict):
        raise error(f"{source}: (top level): expected a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(f"{source}: {validation_message(exc)}") from None
