"""Recorded walkers: resampling to 30 Hz, pieces, and the Parquet file of one recording.

A *recording* is what one input file holds (one SDD video, one CSV file): the ground positions
of its people, resampled onto the simulator's 30 Hz clock. Resampling interpolates linearly
between neighbouring samples of one person, but never across a *gap*: two consecutive samples
of a person further apart in time than ``max_gap_s`` end one contiguous run and start the next.
Each contiguous run is a *piece*; a piece holds every 30 Hz tick ``k / 30`` s that lies inside
its run (the ticks of one piece are consecutive integers, so ``diff(frame) == 1`` within it).
A gap is at most :data:`MAX_GAP_S`: nobody is interpolated across longer, which also bounds
the ticks (and the memory) by the samples the input really holds. A run no person could
walk (:func:`nasfm.world.walks.impossible_step`) is refused, or cut there as at a gap where
the caller asks (:func:`split_at_jumps`: an annotation that jumps).

On disk a recording is ONE Parquet file (written atomically), one row per tick, columns
``person`` (string, the id in the input), ``piece`` (int64, 0..P-1 in the file, rows of one
piece contiguous and in time order), ``frame`` (int64, tick index: time = frame / 30 s), ``t``
(float64 s), ``x`` and ``y`` (float64 m, ground frame: x right, y up, z up out of the ground);
its schema metadata ``nasfm`` holds a JSON document (format, version, input format, source
file, scene, video, rate, and what the import did). :func:`load_recording` raises
:class:`PeopleFileError` (``"<path>: <what>"``) for a file it cannot read.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import CONTROL_RATE
from ..io_utils import atomic_path, safe_child
from ..world.spec import MAX_COORD
from ..world.walks import impossible_step

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "DuplicateSampleError",
    "MAX_GAP_S",
    "MAX_TIME_S",
    "RATE_HZ",
    "PeopleFileError",
    "Recording",
    "SampleError",
    "load_people",
    "load_recording",
    "people_files",
    "resample",
    "split_at_jumps",
    "save_recording",
    "save_recordings",
]

FORMAT = "nasfm.people"
FORMAT_VERSION = 1

#: The simulator's clock (SPEC §2): every piece is sampled at this rate.
RATE_HZ = CONTROL_RATE

#: Ticks this close to a run's end (in ticks) still count as inside it (float rounding).
_TICK_EPS = 1e-6

#: s, the longest gap between two samples of a person that is interpolated over: a longer
#: one always ends a piece (and ``--max-gap`` may not be larger).
MAX_GAP_S = 2.0

#: s, the latest time (and frame / 30 Hz) a sample may have: 11.6 days.
MAX_TIME_S = 1.0e6


class PeopleFileError(ValueError):
    """An input or recording file that cannot be read; the message is ``"<path>: <what>"``."""


class SampleError(ValueError):
    """A sample that cannot be resampled; ``row`` indexes the input arrays."""

    def __init__(self, row: int, detail: str) -> None:
        super().__init__(f"row {row}: {detail}")
        self.row = row
        self.detail = detail


class DuplicateSampleError(SampleError):
    """Two samples of one person at the same time."""


@dataclasses.dataclass(frozen=True)
class Recording:
    """The resampled people of one input file.

    Attributes:
        source: the input file (as given).
        scene: the scene name (SDD: the scene folder; CSV: the file's stem or ``--scene``).
        video: the video within the scene (SDD: ``videoN``; CSV: ``""``).
        input_format: ``"sdd"`` or ``"csv"``.
        person: (N,) str, the input's id of the person of each row.
        piece: (N,) int64, 0..P-1; the rows of one piece are contiguous, in time order.
        frame: (N,) int64, the 30 Hz tick of each row (time = frame / 30 s).
        xy: (N, 2) float64 m, ground position (x right, y up).
        info: what the import did (scale, labels, rows kept and dropped, max gap).
    """

    source: str
    scene: str
    video: str
    input_format: str
    person: np.ndarray
    piece: np.ndarray
    frame: np.ndarray
    xy: np.ndarray
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:
        """``<scene>-<video>`` (or the scene alone): the stem of its Parquet file."""
        return f"{self.scene}-{self.video}" if self.video else self.scene

    @property
    def pieces(self) -> int:
        return int(self.piece.max()) + 1 if self.piece.size else 0

    def piece_bounds(self) -> np.ndarray:
        """(P + 1,) int64: piece ``p`` is rows ``bounds[p]:bounds[p + 1]``."""
        if not self.piece.size:
            return np.zeros(1, dtype=np.int64)
        starts = np.flatnonzero(np.r_[True, self.piece[1:] != self.piece[:-1]])
        return np.r_[starts, self.piece.size].astype(np.int64)

    def piece_xy(self) -> list[np.ndarray]:
        """The pieces' tracks: a list of (T_p, 2) m arrays, one row per 30 Hz tick."""
        b = self.piece_bounds()
        return [self.xy[b[p] : b[p + 1]] for p in range(b.size - 1)]

    def metadata(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "input_format": self.input_format,
            "source": self.source,
            "scene": self.scene,
            "video": self.video,
            "rate_hz": RATE_HZ,
            "rows": int(self.piece.size),
            "pieces": self.pieces,
            "info": self.info,
        }


# ----------------------------------------------------------------------------- resampling


def split_at_jumps(t: np.ndarray, xy: np.ndarray, start: np.ndarray) -> list[int]:
    """Cut every walk where no person could have moved so (:func:`~nasfm.world.walks.
    impossible_step`), in place: ``start[i]`` becomes True at each cut. Returns the cuts.

    Each pass finds the first impossible step (or, where no step is impossible, window) from
    the walk the last cut was in on, and starts a new walk at the sample that ends it — never a
    walk's first sample, so every pass cuts and the passes end; a last pass over everything
    confirms that every walk is possible.
    """
    cuts: list[int] = []
    lo = 0
    while True:
        bad = impossible_step(t[lo:], xy[lo:], start[lo:])
        if bad is None:
            if lo == 0:
                return cuts
            lo = 0  # a step is looked for before a window: once the rest is clean, all again
            continue
        i = lo + bad[0]
        if start[i]:  # cannot happen: a step or window ends past its walk's first sample
            raise RuntimeError(f"split_at_jumps: sample {i} already starts a walk")
        start[i] = True
        cuts.append(i)
        lo = int(np.flatnonzero(start[:i])[-1])  # the walk that was cut: checked again
    return cuts


def resample(
    person: np.ndarray,
    t: np.ndarray,
    xy: np.ndarray,
    max_gap_s: float,
    rate_hz: float = RATE_HZ,
    min_ticks: int = 2,
    splits: list[int] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Resample people's samples onto a ``rate_hz`` clock, keeping the gaps (batched, no loop).

    Args:
        person: (N,) the person of each sample (any sortable dtype).
        t: (N,) s, the time of each sample; no two samples of a person at the same time.
        xy: (N, 2) m, the positions.
        max_gap_s: s, two consecutive samples of a person further apart than this are on
            different pieces (nothing is interpolated between them); at most
            :data:`MAX_GAP_S`.
        rate_hz: the output clock.
        min_ticks: pieces with fewer ticks are dropped.
        splits: None: a step no person could make is refused (:class:`SampleError`); a list:
            the walk is cut there instead, as at a gap (nothing interpolated across it), and
            the input row of each cut is appended (an annotation that jumps, e.g. when two
            people's boxes swap ids: :func:`split_at_jumps`).

    Returns:
        ``(person, piece, frame, xy)`` of the output rows: (M,), (M,) int64 piece 0..P-1 in
        order of (person, time), (M,) int64 tick (time = frame / rate_hz), (M, 2) m.

    Raises:
        DuplicateSampleError: two samples of a person at one time (``row`` into the inputs).
        SampleError: a step no person could make within a run (``row``: the sample ending it).
        ValueError: ``max_gap_s`` out of range.
    """
    t = np.asarray(t, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not 0.0 < max_gap_s <= MAX_GAP_S:
        raise ValueError(f"max gap {max_gap_s} s: must lie in (0, {MAX_GAP_S:g}] s")
    if t.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return np.asarray(person)[:0], empty, empty.copy(), np.zeros((0, 2))
    order = np.lexsort((t, person))
    p, ts, pos = np.asarray(person)[order], t[order], xy[order]
    same = p[1:] == p[:-1]
    dt = np.diff(ts)
    dup = np.flatnonzero(same & (dt <= 0))
    if dup.size:
        i = order[dup[0] + 1]
        raise DuplicateSampleError(
            int(i), f"person {str(p[dup[0]])} has two samples at {float(ts[dup[0]]):g} s"
        )
    start = np.r_[True, ~same | (dt > max_gap_s)]
    if splits is not None:
        splits += [int(order[i]) for i in split_at_jumps(ts, pos, start)]
    bad = impossible_step(ts, pos, start)
    if bad is not None:
        raise SampleError(int(order[bad[0]]), f"person {str(p[bad[0]])} {bad[1]}")
    run = np.cumsum(start) - 1  # (N,) run of each sorted sample
    first = np.flatnonzero(start)
    last = np.r_[first[1:], ts.size] - 1
    k0 = np.ceil(ts[first] * rate_hz - _TICK_EPS).astype(np.int64)
    k1 = np.floor(ts[last] * rate_hz + _TICK_EPS).astype(np.int64)
    n = np.maximum(k1 - k0 + 1, 0)
    n[n < min_ticks] = 0
    total = int(n.sum())
    rows = np.repeat(np.arange(first.size), n)  # (M,) run of each output tick
    offset = np.r_[0, np.cumsum(n)[:-1]]
    frame = k0[rows] + (np.arange(total) - offset[rows])
    tq = np.clip(frame / rate_hz, ts[first][rows], ts[last][rows])
    # One increasing key over all runs: run r lives in [r * span, r * span + its duration].
    t0 = ts[first]
    span = float((ts[last] - t0).max()) + 1.0
    key = run * span + (ts - t0[run])
    keyq = rows * span + (tq - t0[rows])
    out_xy = np.stack([np.interp(keyq, key, pos[:, 0]), np.interp(keyq, key, pos[:, 1])], axis=1)
    kept = np.flatnonzero(n > 0)
    piece = np.searchsorted(kept, rows).astype(np.int64)
    return p[first][rows], piece, frame.astype(np.int64), out_xy


# ----------------------------------------------------------------------------- files


def save_recording(rec: Recording, path: str | os.PathLike[str]) -> Path:
    """Write one recording as a Parquet file, atomically (see the module notes)."""
    path = Path(path)
    table = pa.table(
        {
            "person": pa.array(np.asarray(rec.person).astype(str), type=pa.string()),
            "piece": pa.array(rec.piece, type=pa.int64()),
            "frame": pa.array(rec.frame, type=pa.int64()),
            "t": pa.array(rec.frame / RATE_HZ, type=pa.float64()),
            "x": pa.array(rec.xy[:, 0], type=pa.float64()),
            "y": pa.array(rec.xy[:, 1], type=pa.float64()),
        }
    )
    table = table.replace_schema_metadata({"nasfm": json.dumps(rec.metadata())})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


_COLUMNS = ("person", "piece", "frame", "x", "y")


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording written by :func:`save_recording`.

    Raises:
        PeopleFileError: ``"<path>: <what>"`` for a missing, unreadable or foreign file.
    """
    path = Path(path)
    if not path.is_file():
        raise PeopleFileError(f"{path}: no such file")
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise PeopleFileError(f"{path}: not a Parquet file ({_first_line(exc)})") from None
    raw = (table.schema.metadata or {}).get(b"nasfm")
    try:
        meta = json.loads(raw) if raw else None
    except json.JSONDecodeError:
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PeopleFileError(f"{path}: not a NASFM people file (no {FORMAT!r} metadata)")
    if meta.get("version") != FORMAT_VERSION:
        raise PeopleFileError(f"{path}: people file version {meta.get('version')!r} unsupported")
    missing = [c for c in _COLUMNS if c not in table.column_names]
    if missing:
        raise PeopleFileError(f"{path}: missing column {missing[0]!r}")
    try:
        col = {c: table.column(c).to_numpy() for c in _COLUMNS}
        piece = np.asarray(col["piece"], dtype=np.int64)
        frame = np.asarray(col["frame"], dtype=np.int64)
        xy = np.stack([col["x"], col["y"]], axis=1).astype(np.float64)
    except (pa.ArrowException, TypeError, ValueError) as exc:
        raise PeopleFileError(f"{path}: a column of the wrong type ({_first_line(exc)})") from None
    _check_rows(path, piece, frame, xy)
    return Recording(
        source=str(meta.get("source", "")),
        scene=str(meta.get("scene", "")),
        video=str(meta.get("video", "")),
        input_format=str(meta.get("input_format", "")),
        person=np.asarray(col["person"]).astype(str),
        piece=piece,
        frame=frame,
        xy=xy,
        info=dict(meta.get("info") or {}),
    )


def save_recordings(recordings: list[Recording], folder: str | os.PathLike[str]) -> list[Path]:
    """Write recordings as ``<folder>/<name>.parquet``, refusing two of one name (none written).

    Raises:
        ValueError: two recordings would both write one file.
        OutputPathError: a name that is not a plain file name in ``folder`` (``../x``).
    """
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"two inputs would both write {dup}.parquet: give --scene or rename")
    paths = [safe_child(folder, r.name, f"{r.source}: scene", ".parquet") for r in recordings]
    return [save_recording(r, path) for r, path in zip(recordings, paths, strict=True)]


def people_files(folder: str | os.PathLike[str]) -> list[Path]:
    """The recordings (``*.parquet``) of a folder written by ``nasfm people import``, sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        raise PeopleFileError(f"{folder}: no such folder")
    files = sorted(folder.glob("*.parquet"))
    if not files:
        raise PeopleFileError(f"{folder}: no people files (*.parquet from nasfm people import)")
    return files


def load_people(folder: str | os.PathLike[str]) -> list[Recording]:
    """Every recording of a folder (:func:`people_files`), in file order."""
    return [load_recording(f) for f in people_files(folder)]


def _check_rows(path: Path, piece: np.ndarray, frame: np.ndarray, xy: np.ndarray) -> None:
    """Refuse rows that :func:`save_recording` cannot have written (module notes)."""
    bad = ~(np.abs(xy) <= MAX_COORD).all(axis=1)  # NaN fails too
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        c = 0 if not np.abs(xy[i, 0]) <= MAX_COORD else 1
        v = xy[i, c]
        c = "xy"[c]
        raise PeopleFileError(
            f"{path}: column {c!r} row {i}: {v:g} is not a finite position within ±{MAX_COORD:g} m"
        )
    new = np.diff(piece) != 0
    checks = (
        (frame < 0, "frame", "a negative tick"),
        (frame > MAX_TIME_S * RATE_HZ, "frame", "a tick beyond the latest time"),
        (np.r_[piece[:1] != 0, (np.diff(piece) < 0) | (np.diff(piece) > 1)],
         "piece", "pieces must be numbered 0, 1, ... in order"),
        (np.r_[False, ~new & (np.diff(frame) != 1)], "frame",
         "the ticks of one piece must be consecutive"),
    )  # fmt: skip
    for mask, column, reason in checks:
        if mask.any():
            i = int(np.flatnonzero(mask)[0])
            raise PeopleFileError(f"{path}: column {column!r} row {i}: {reason}")
    bad_walk = impossible_step(frame / RATE_HZ, xy, np.r_[True, new])
    if bad_walk is not None:
        raise PeopleFileError(f"{path}: row {bad_walk[0]}: a person {bad_walk[1]}")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
