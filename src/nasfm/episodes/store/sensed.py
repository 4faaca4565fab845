"""The optional sensed layer of an episode file (:class:`~nasfm.sim.episode.SensedLayer`).

Four columns, all or none (absent: an episode flown on the map and the truth, or a file
written before the layer existed): ``sensed_scanned`` (bool) and three lists of float32,
each row the frame's points flattened (``x, y, z, x, y, z, ...`` for ``sensed_hits``,
``x, y, ...`` for ``sensed_detections`` and ``sensed_tracks``). The reader refuses a
partial set, a null, a list of the wrong length or type, a non-finite point or one beyond
:data:`~nasfm.world.spec.MAX_COORD`, and hits in a frame not ``scanned``: one line naming the
file and the column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from ...sim.episode import Ragged, SensedLayer
from ...world.spec import MAX_COORD
from .schema import _SENSED_POINTS, _SENSED_SCANNED


class SensedFieldError(ValueError):
    """A malformed sensed column: ``"column '<name>' <what is wrong>"`` (the path added)."""


def sensed_columns(layer: SensedLayer, T: int) -> list[tuple[pa.Field, pa.Array]]:
    """The layer's fields and arrays, in the schema's order (``T``: the episode's frames)."""
    name, _, _ = _SENSED_SCANNED
    scanned = np.asarray(layer.scanned, dtype=bool)
    if scanned.shape != (T,):
        raise ValueError(f"episode.sensed.scanned: shape {scanned.shape}, expected ({T},)")
    out = [(pa.field(name, pa.bool_(), nullable=False), pa.array(scanned, type=pa.bool_()))]
    for (col, dim, unit), attr in zip(
        _SENSED_POINTS, ("hits", "detections", "tracks"), strict=True
    ):
        rag: Ragged = getattr(layer, attr)
        values = np.asarray(rag.values, dtype=np.float32)
        if rag.rows != T or values.ndim != 2 or values.shape[1] != dim:
            raise ValueError(
                f"episode.sensed.{attr}: {rag.rows} rows of {values.shape[1:]} points, "
                f"expected {T} rows of ({dim},)"
            )
        steps = np.diff(rag.offsets)
        if rag.offsets[0] != 0 or (steps < 0).any() or rag.offsets[-1] != len(values):
            raise ValueError(
                f"episode.sensed.{attr}: offsets are not 0, non-decreasing, {len(values)} last"
            )
        offsets = pa.array(np.asarray(rag.offsets, dtype=np.int64) * dim, type=pa.int32())
        arr = pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), type=pa.float32()))
        field = pa.field(col, pa.list_(pa.float32()), nullable=False, metadata={"unit": unit})
        out.append((field, arr))
    return out


def read_sensed(path: Path, table: pa.Table) -> SensedLayer | None:
    """The sensed layer of a file (None where it has none); a bad one raises ValueError with
    ``"<path>: column '<name>' ..."``."""
    names = [_SENSED_SCANNED[0]] + [c[0] for c in _SENSED_POINTS]
    present = [n for n in names if n in table.column_names]
    if not present:
        return None
    try:
        if len(present) < len(names):
            missing = next(n for n in names if n not in present)
            raise SensedFieldError(f"column {missing!r} missing (the sensed layer has all four)")
        scanned = _scanned(table)
        hits, det, trk = (_points(table, col, dim) for col, dim, _ in _SENSED_POINTS)
    except SensedFieldError as exc:
        raise ValueError(f"{path}: {exc}") from None
    empty_unscanned = hits.lengths[~scanned] == 0
    if not empty_unscanned.all():
        row = int(np.flatnonzero(~scanned)[np.argmin(empty_unscanned)])
        col = _SENSED_POINTS[0][0]
        raise ValueError(f"{path}: column {col!r} row {row}: hits in a frame not scanned")
    return SensedLayer(scanned=scanned, hits=hits, detections=det, tracks=trk)


def _scanned(table: pa.Table) -> np.ndarray:
    name = _SENSED_SCANNED[0]
    col = table.column(name)
    if not pa.types.is_boolean(col.type):
        raise SensedFieldError(f"column {name!r}: type {col.type}, expected bool")
    if col.null_count:
        raise SensedFieldError(f"column {name!r} has {col.null_count} missing values")
    return np.asarray(col.to_numpy(), dtype=bool)


def _points(table: pa.Table, name: str, dim: int) -> Ragged:
    """A list column as (T rows, ``dim``) float32 points, checked."""
    col = table.column(name)
    if not (pa.types.is_list(col.type) or pa.types.is_large_list(col.type)) or not (
        pa.types.is_floating(col.type.value_type)
    ):
        raise SensedFieldError(f"column {name!r}: type {col.type}, expected a list of float")
    if col.null_count:
        raise SensedFieldError(f"column {name!r} has {col.null_count} missing rows")
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    flat = arr.flatten()
    if flat.null_count:
        raise SensedFieldError(f"column {name!r} has {flat.null_count} missing values")
    lengths = np.asarray(arr.value_lengths().to_numpy(zero_copy_only=False), dtype=np.int64)
    bad = lengths % dim != 0
    if bad.any():
        row = int(np.argmax(bad))
        raise SensedFieldError(
            f"column {name!r} row {row}: {lengths[row]} values is not a whole number of "
            f"points of {dim}"
        )
    values = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float64)
    far = ~(np.abs(values) <= MAX_COORD)  # NaN compares False: bad too
    if far.any():
        row = int(np.searchsorted(np.cumsum(lengths), int(np.argmax(far)), side="right"))
        value = float(values[int(np.argmax(far))])
        raise SensedFieldError(
            f"column {name!r} row {row}: {value!r} is not a finite value within ±{MAX_COORD:g} m"
        )
    offsets = np.concatenate([[0], np.cumsum(lengths // dim)]).astype(np.int64)
    return Ragged(values.astype(np.float32).reshape(-1, dim), offsets)
