"""Import of real walkers: Stanford Drone Dataset annotations and plain CSV tracks.

Both readers parse a whole file at once (``pyarrow.csv``), convert and filter with numpy, and
resample with :func:`~nasfm.people.tracks.resample` (30 Hz, gaps kept): no Python loop per row.
Only when a file fails to parse is it scanned line by line, to name the first bad line.

**Stanford Drone Dataset** (Robicquet et al., ECCV 2016): ``SCENE/videoN/annotations.txt``,
10 space-separated columns per line (track id, box xmin ymin xmax ymax in pixels with the
image's y pointing down, frame, lost, occluded, generated, quoted label). A person's position is
the box centre times the video's ``scale`` (m per pixel, from ``estimated_scales.yaml`` found in
the folders above the file), with the image's y flipped (``y = -y_px * scale``) so that the
ground frame is right-handed. Rows with ``lost = 1`` are dropped (the person is out of view: a
gap), and only the chosen labels are kept (``"Pedestrian"`` by default). Frames are at
:data:`SDD_FPS`; a missing frame is a gap.

**CSV**: a header naming at least ``time``, ``id``, ``x``, ``y`` (time in s, positions in m,
ground frame, any rate; other columns are ignored), one sample per line. Two samples of a
person further apart than ``max_gap_s`` (default 1.5 × the file's median sampling interval,
at most :data:`~nasfm.people.tracks.MAX_GAP_S`) are a gap.

**Refused** (one line naming the file, the line and the field): a missing value (an empty
field, ``NA``, ``null``, ...), a time or frame that is not a finite number in
[0, :data:`~nasfm.people.tracks.MAX_TIME_S`], a position beyond the scene's
±:data:`~nasfm.world.spec.MAX_COORD` m, a scale that is not a positive number, an id longer
than :data:`MAX_ID_CHARS`, and a step no person could walk (faster than a running person,
more abrupt than one accelerates: :mod:`nasfm.world.walks`). A file without samples is refused;
one whose people are all too short for a piece yields an empty recording.

Errors are :class:`~nasfm.people.tracks.PeopleFileError` with one line ``"<file>: line N:
<what>"`` (or ``"<file>: <what>"``).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import yaml

from ..world.spec import MAX_COORD
from .tracks import MAX_GAP_S, MAX_TIME_S, PeopleFileError, Recording, SampleError, resample

_T = TypeVar("_T")

__all__ = [
    "MAX_ID_CHARS",
    "SDD_COLUMNS",
    "SDD_FPS",
    "SDD_LABELS",
    "check_max_gap",
    "find_sdd_files",
    "read_csv",
    "read_sdd",
    "sdd_scales",
]

#: Frames per second of the SDD videos (annotations every frame).
SDD_FPS = 30.0

#: The labels of the SDD annotations.
SDD_LABELS: tuple[str, ...] = ("Pedestrian", "Biker", "Skater", "Cart", "Car", "Bus")

SDD_COLUMNS: tuple[str, ...] = (
    "id", "xmin", "ymin", "xmax", "ymax", "frame", "lost", "occluded", "generated", "label",
)  # fmt: skip

SCALES_FILE = "estimated_scales.yaml"
CSV_COLUMNS: tuple[str, ...] = ("time", "id", "x", "y")

#: The longest id of a person (characters): each output row holds its person's id.
MAX_ID_CHARS = 64


# ----------------------------------------------------------------------------- helpers


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise PeopleFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise PeopleFileError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _data_lines(data: bytes, skip: int) -> np.ndarray:
    """(R,) int64, the 1-based line number of each non-empty line after the first ``skip``."""
    b = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(b == 10)
    if b.size and b[-1] != 10:
        ends = np.r_[ends, b.size]
    starts = np.r_[0, ends[:-1] + 1]
    length = ends - starts
    has_cr = (length > 0) & (b[np.maximum(ends - 1, 0)] == 13)
    nonempty = (length - has_cr) > 0
    lines = np.arange(1, ends.size + 1)[nonempty]
    return lines[skip:]


def _first_bad_line(
    path: Path, data: bytes, fields: int, numeric: Sequence[int], skip: int, integer: bool = False
) -> str:
    """Error path only: scan the lines for the first one that does not parse."""
    sep = None if fields == len(SDD_COLUMNS) else ","
    for n, raw in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        if n <= skip or not raw.strip():
            continue
        parts = raw.split(sep)
        if len(parts) != fields:
            return f"{path}: line {n}: expected {fields} fields, got {len(parts)}"
        for i in numeric:
            try:
                value = float(parts[i])
            except ValueError:
                return f"{path}: line {n}: field {i + 1} is not a number: {parts[i].strip()!r}"
            if integer and not (math.isfinite(value) and value == int(value)):
                return f"{path}: line {n}: field {i + 1} is not an integer: {parts[i].strip()!r}"
    return f"{path}: cannot parse"


#: What a CSV field may hold for a missing value (pyarrow's defaults, and Python's ``None``).
_NULLS = [*pacsv.ConvertOptions().null_values, "None"]


def _refuse_missing(path: Path, lines: np.ndarray, table: pa.Table, columns: Sequence[str]) -> None:
    """Refuse the first row with a missing value (an empty field, ``NA``, ``null``, ...)."""
    first: tuple[int, str] | None = None
    for c in columns:
        null = table.column(c).is_null().to_numpy(zero_copy_only=False)
        if null.any():
            i = int(np.flatnonzero(null)[0])
            first = min(first or (i, c), (i, c))
    if first is not None:
        i, c = first
        raise PeopleFileError(
            f"{path}: line {lines[i]}: {c} is missing (empty, NA, NaN, null, ...)"
        )


def _check_range(
    path: Path, lines: np.ndarray, name: str, v: np.ndarray, lo: float, hi: float, unit: str
) -> None:
    """Refuse the first value that is not a finite number in ``[lo, hi]`` (unit for the text)."""
    bad = ~((v >= lo) & (v <= hi))  # NaN fails both
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        x = float(v[i])
        what = (f"{x:g} is not a finite number" if not math.isfinite(x)
                else f"{x:g}{unit} lies outside [{lo:g}, {hi:g}]{unit}")  # fmt: skip
        raise PeopleFileError(f"{path}: line {lines[i]}: {name} {what}")


def _check_walks(path: Path, lines: np.ndarray, call: Callable[[], _T]) -> _T:
    """``call()`` (a resampling), its :class:`SampleError` as the input line's one line."""
    try:
        return call()
    except SampleError as exc:
        raise PeopleFileError(f"{path}: line {lines[exc.row]}: {exc.detail}") from None


def check_max_gap(value: float, what: str = "max_gap_s") -> float:
    """Refuse a gap (s) that is not a number in (0, :data:`~nasfm.people.tracks.MAX_GAP_S`].

    Raises:
        ValueError: ``"<what>: ..."``.
    """
    if not 0.0 < value <= MAX_GAP_S:  # NaN fails too
        raise ValueError(
            f"{what}: {value:g} s is not a gap in (0, {MAX_GAP_S:g}] s: nobody is interpolated "
            f"across more than {MAX_GAP_S:g} s"
        )
    return value


# ----------------------------------------------------------------------------- SDD


def find_sdd_files(paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The ``annotations.txt`` files under the given folders (or the files themselves)."""
    files: list[Path] = []
    for item in map(Path, paths):
        if item.is_dir():
            found = sorted(item.rglob("annotations.txt"))
            if not found:
                raise PeopleFileError(f"{item}: no SDD annotations (SCENE/videoN/annotations.txt)")
            files += found
        elif item.is_file():
            files.append(item)
        else:
            raise PeopleFileError(f"{item}: no such file or directory")
    return files


def sdd_scales(annotations: Path) -> tuple[Path, dict[str, dict[str, float]]]:
    """The ``estimated_scales.yaml`` in a folder above an annotations file, parsed.

    Returns:
        ``(path, {scene: {video: scale}})``, scale in m per pixel.
    """
    for folder in list(annotations.resolve().parents)[:4]:
        candidate = folder / SCALES_FILE
        if candidate.is_file():
            break
    else:
        raise PeopleFileError(f"{annotations}: no {SCALES_FILE} in the folders above it")
    return candidate, _parse_scales(candidate, candidate.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _parse_scales(candidate: Path, _mtime_ns: int) -> dict[str, dict[str, float]]:
    """The scales file, parsed once per file version (a whole folder shares one)."""
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when built with it
    try:
        doc = yaml.load(candidate.read_text(), Loader=loader)  # noqa: S506 - a safe loader
        scales = {
            str(s): {str(v): float(entry["scale"]) for v, entry in videos.items()}
            for s, videos in doc.items()
        }
    except (yaml.YAMLError, AttributeError, KeyError, TypeError, ValueError) as exc:
        raise PeopleFileError(f"{candidate}: not a scales file ({exc})") from None
    return scales


def read_sdd(
    path: str | os.PathLike[str],
    labels: Sequence[str] = ("Pedestrian",),
    scale: float | None = None,
    min_ticks: int = 2,
    split_jumps: bool = False,
) -> Recording:
    """One SDD video's annotations -> a 30 Hz :class:`Recording` (see the module notes).

    Args:
        path: ``.../SCENE/videoN/annotations.txt``.
        labels: the labels kept.
        scale: m per pixel; default: the video's entry in ``estimated_scales.yaml``.
        min_ticks: pieces shorter than this are dropped.
        split_jumps: a box that jumps where no person could (SDD's annotations swap ids now
            and then) cuts its walk there, as a gap, instead of refusing the video; the cuts
            are counted in the recording's ``info["cut_at_jumps"]``.
    """
    path = Path(path)
    unknown = sorted(set(labels) - set(SDD_LABELS))
    if unknown:
        raise ValueError(f"unknown SDD label {unknown[0]!r}: one of {', '.join(SDD_LABELS)}")
    video, scene = path.parent.name, path.parent.parent.name
    info: dict[str, object] = {}
    where = "scale"
    if scale is None:
        scales_path, scales = sdd_scales(path)
        if video not in scales.get(scene, {}):
            raise PeopleFileError(f"{scales_path}: no scale for {scene}/{video}")
        scale = scales[scene][video]
        info["scales_file"] = str(scales_path)
        where = f"{scales_path}: {scene}.{video}.scale"
    if not (math.isfinite(scale) and scale > 0.0):
        raise PeopleFileError(f"{where}: {scale!r} is not a positive number of m per pixel")
    data = _read_bytes(path)
    lines = _data_lines(data, 0)
    if lines.size == 0:
        raise PeopleFileError(f"{path}: no annotations (an empty file)")
    types = {c: pa.int64() for c in SDD_COLUMNS[:9]} | {"label": pa.string()}
    try:
        table = pacsv.read_csv(
            pa.py_buffer(data),
            read_options=pacsv.ReadOptions(column_names=list(SDD_COLUMNS)),
            parse_options=pacsv.ParseOptions(delimiter=" ", quote_char='"'),
            convert_options=pacsv.ConvertOptions(column_types=types, null_values=_NULLS),
        )
    except pa.ArrowInvalid:
        raise PeopleFileError(_first_bad_line(path, data, 10, range(9), 0, integer=True)) from None
    _refuse_missing(path, lines, table, SDD_COLUMNS)
    col = {c: table.column(c).to_numpy() for c in SDD_COLUMNS[:9]}
    _check_range(path, lines, "frame", col["frame"], 0, MAX_TIME_S * SDD_FPS, "")
    lost = col["lost"]
    bad = np.flatnonzero((lost != 0) & (lost != 1))
    if bad.size:
        raise PeopleFileError(
            f"{path}: line {lines[bad[0]]}: lost must be 0 or 1, got {lost[bad[0]]}"
        )
    label = table.column("label")
    known = pc.is_in(label, value_set=pa.array(SDD_LABELS)).to_numpy(zero_copy_only=False)
    if not known.all():
        i = int(np.flatnonzero(~known)[0])
        raise PeopleFileError(f"{path}: line {lines[i]}: unknown label {label[i].as_py()!r}")
    chosen = pc.is_in(label, value_set=pa.array(list(labels))).to_numpy(zero_copy_only=False)
    keep = (lost == 0) & chosen
    kept = lines[keep]
    cx = 0.5 * (col["xmin"][keep] + col["xmax"][keep]) * scale
    cy = -0.5 * (col["ymin"][keep] + col["ymax"][keep]) * scale
    for name, v in (("x", cx), ("y", cy)):
        where = f"{name} (the box centre at {scale:g} m/px)"
        _check_range(path, kept, where, v, -MAX_COORD, MAX_COORD, " m")
    t = col["frame"][keep] / SDD_FPS
    cuts: list[int] | None = [] if split_jumps else None
    person, piece, frame, xy = _check_walks(path, kept, lambda: resample(
        col["id"][keep], t, np.stack([cx, cy], axis=1), 1.5 / SDD_FPS, min_ticks=min_ticks,
        splits=cuts,
    ))  # fmt: skip
    if cuts is not None:
        info["cut_at_jumps"] = len(cuts)
    info |= {
        "scale_m_per_px": scale,
        "labels": list(labels),
        "rows_read": int(lost.size),
        "rows_lost": int(np.count_nonzero(lost == 1)),
        "rows_kept": int(np.count_nonzero(keep)),
        "max_gap_s": 1.5 / SDD_FPS,
    }
    ids, inverse = np.unique(person, return_inverse=True)  # str() of each id once, not per row
    names = ids.astype(str)[inverse]
    return Recording(str(path), scene, video, "sdd", names, piece, frame, xy, info)


# ----------------------------------------------------------------------------- CSV


def read_csv(
    path: str | os.PathLike[str],
    scene: str | None = None,
    max_gap_s: float | None = None,
    min_ticks: int = 2,
) -> Recording:
    """A CSV of ``time, id, x, y`` (s, m, any rate) -> a 30 Hz :class:`Recording`.

    Args:
        path: the file; its header names the columns (any order, extra columns ignored).
        scene: the scene name (default: the file's stem).
        max_gap_s: s, a larger interval between two samples of a person is a gap (default:
            1.5 × the file's median interval between consecutive samples of a person; at most
            :data:`~nasfm.people.tracks.MAX_GAP_S`).
        min_ticks: pieces shorter than this are dropped.
    """
    path = Path(path)
    if max_gap_s is not None:
        check_max_gap(max_gap_s)
    data = _read_bytes(path)
    header = data.split(b"\n", 1)[0].decode("utf-8", errors="replace").strip()
    names = [h.strip() for h in header.split(",")]
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise PeopleFileError(f"{path}: line 1: no column {missing[0]!r} (need time, id, x, y)")
    lines = _data_lines(data, 1)
    if lines.size == 0:
        raise PeopleFileError(f"{path}: no samples: only a header (time, id, x, y below it)")
    types = {"time": pa.float64(), "id": pa.string(), "x": pa.float64(), "y": pa.float64()}
    try:
        table = pacsv.read_csv(
            pa.py_buffer(data),
            read_options=pacsv.ReadOptions(column_names=names, skip_rows=1),
            convert_options=pacsv.ConvertOptions(
                column_types=types,
                include_columns=list(CSV_COLUMNS),
                null_values=_NULLS,
                strings_can_be_null=True,
            ),  # fmt: skip
        )
    except pa.ArrowInvalid:
        numeric = [names.index(c) for c in ("time", "x", "y")]
        raise PeopleFileError(_first_bad_line(path, data, len(names), numeric, 1)) from None
    _refuse_missing(path, lines, table, CSV_COLUMNS)
    id_chars = pc.utf8_length(table.column("id")).to_numpy(zero_copy_only=False)
    if id_chars.max() > MAX_ID_CHARS:  # before numpy gives every row the longest id's width
        i = int(np.argmax(id_chars > MAX_ID_CHARS))
        raise PeopleFileError(
            f"{path}: line {lines[i]}: id of {id_chars[i]} characters, more than {MAX_ID_CHARS}"
        )
    t = table.column("time").to_numpy(zero_copy_only=False).astype(np.float64)
    xy = np.stack([table.column(c).to_numpy(zero_copy_only=False) for c in "xy"], axis=1)
    _check_range(path, lines, "time", t, 0.0, MAX_TIME_S, " s")
    for i, c in enumerate("xy"):
        _check_range(path, lines, c, xy[:, i], -MAX_COORD, MAX_COORD, " m")
    ids = np.asarray(table.column("id").to_numpy(zero_copy_only=False)).astype(str)
    if max_gap_s is None:
        order = np.lexsort((t, ids))
        same = ids[order][1:] == ids[order][:-1]
        dt = np.diff(t[order])[same]
        dt = dt[dt > 0]
        max_gap_s = min(1.5 * float(np.median(dt)) if dt.size else 1.0, MAX_GAP_S)
    person, piece, frame, xy_out = _check_walks(
        path, lines, lambda: resample(ids, t, xy, max_gap_s, min_ticks=min_ticks)
    )
    info = {"rows_read": int(t.size), "max_gap_s": max_gap_s}
    name = scene or path.stem
    return Recording(str(path), name, "", "csv", person, piece, frame, xy_out, info)
