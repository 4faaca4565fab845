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
person further apart than ``max_gap_s`` (default 1.5 × the file's median sampling interval)
are a gap.

Errors are :class:`~nasfm.people.tracks.PeopleFileError` with one line ``"<file>: line N:
<what>"`` (or ``"<file>: <what>"``).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import yaml

from .tracks import DuplicateSampleError, PeopleFileError, Recording, resample

__all__ = [
    "SDD_COLUMNS",
    "SDD_FPS",
    "SDD_LABELS",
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


def _first_bad_line(path: Path, data: bytes, fields: int, numeric: Sequence[int], skip: int) -> str:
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
                float(parts[i])
            except ValueError:
                return f"{path}: line {n}: field {i + 1} is not a number: {parts[i].strip()!r}"
    return f"{path}: cannot parse"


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
) -> Recording:
    """One SDD video's annotations -> a 30 Hz :class:`Recording` (see the module notes).

    Args:
        path: ``.../SCENE/videoN/annotations.txt``.
        labels: the labels kept.
        scale: m per pixel; default: the video's entry in ``estimated_scales.yaml``.
        min_ticks: pieces shorter than this are dropped.
    """
    path = Path(path)
    unknown = sorted(set(labels) - set(SDD_LABELS))
    if unknown:
        raise ValueError(f"unknown SDD label {unknown[0]!r}: one of {', '.join(SDD_LABELS)}")
    video, scene = path.parent.name, path.parent.parent.name
    info: dict[str, object] = {}
    if scale is None:
        scales_path, scales = sdd_scales(path)
        if video not in scales.get(scene, {}):
            raise PeopleFileError(f"{scales_path}: no scale for {scene}/{video}")
        scale = scales[scene][video]
        info["scales_file"] = str(scales_path)
    data = _read_bytes(path)
    types = {c: pa.int64() for c in SDD_COLUMNS[:9]} | {"label": pa.string()}
    try:
        table = pacsv.read_csv(
            pa.py_buffer(data),
            read_options=pacsv.ReadOptions(column_names=list(SDD_COLUMNS)),
            parse_options=pacsv.ParseOptions(delimiter=" ", quote_char='"'),
            convert_options=pacsv.ConvertOptions(column_types=types),
        )
    except pa.ArrowInvalid:
        raise PeopleFileError(_first_bad_line(path, data, 10, range(9), 0)) from None
    col = {c: table.column(c).to_numpy() for c in SDD_COLUMNS[:9]}
    lines = _data_lines(data, 0)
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
    cx = 0.5 * (col["xmin"][keep] + col["xmax"][keep]) * scale
    cy = -0.5 * (col["ymin"][keep] + col["ymax"][keep]) * scale
    t = col["frame"][keep] / SDD_FPS
    try:
        person, piece, frame, xy = resample(
            col["id"][keep], t, np.stack([cx, cy], axis=1), 1.5 / SDD_FPS, min_ticks=min_ticks
        )
    except DuplicateSampleError as exc:
        line = lines[np.flatnonzero(keep)[exc.row]]
        raise PeopleFileError(f"{path}: line {line}: {exc.detail}") from None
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
            1.5 × the file's median interval between consecutive samples of a person).
        min_ticks: pieces shorter than this are dropped.
    """
    path = Path(path)
    data = _read_bytes(path)
    header = data.split(b"\n", 1)[0].decode("utf-8", errors="replace").strip()
    names = [h.strip() for h in header.split(",")]
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise PeopleFileError(f"{path}: line 1: no column {missing[0]!r} (need time, id, x, y)")
    types = {"time": pa.float64(), "id": pa.string(), "x": pa.float64(), "y": pa.float64()}
    try:
        table = pacsv.read_csv(
            pa.py_buffer(data),
            read_options=pacsv.ReadOptions(column_names=names, skip_rows=1),
            convert_options=pacsv.ConvertOptions(
                column_types=types, include_columns=list(CSV_COLUMNS)
            ),
        )
    except pa.ArrowInvalid:
        numeric = [names.index(c) for c in ("time", "x", "y")]
        raise PeopleFileError(_first_bad_line(path, data, len(names), numeric, 1)) from None
    lines = _data_lines(data, 1)
    t = table.column("time").to_numpy(zero_copy_only=False).astype(np.float64)
    xy = np.stack([table.column(c).to_numpy(zero_copy_only=False) for c in "xy"], axis=1)
    ids = np.asarray(table.column("id").to_numpy(zero_copy_only=False)).astype(str)
    finite = np.isfinite(t) & np.isfinite(xy).all(axis=1) & (ids != "") & (ids != "None")
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise PeopleFileError(f"{path}: line {lines[i]}: time, id, x and y must all be given")
    if max_gap_s is None:
        order = np.lexsort((t, ids))
        same = ids[order][1:] == ids[order][:-1]
        dt = np.diff(t[order])[same]
        dt = dt[dt > 0]
        max_gap_s = 1.5 * float(np.median(dt)) if dt.size else 1.0
    try:
        person, piece, frame, xy_out = resample(ids, t, xy, max_gap_s, min_ticks=min_ticks)
    except DuplicateSampleError as exc:
        raise PeopleFileError(f"{path}: line {lines[exc.row]}: {exc.detail}") from None
    info = {"rows_read": int(t.size), "max_gap_s": max_gap_s}
    name = scene or path.stem
    return Recording(str(path), name, "", "csv", person, piece, frame, xy_out, info)
