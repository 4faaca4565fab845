"""Datasets on disk: one `.npz` file, written atomically, read back with one-line errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ...io_utils import atomic_path
from ...loaders import read_tagged_npz
from ...stages import ModelKind as Kind
from .records import (
    FORMAT,
    FORMAT_VERSION,
    MAX_DATASET_BYTES,
    Dataset,
    DatasetError,
    Source,
    Standardisation,
)

# ----------------------------------------------------------------------------- files


_ARRAYS = ("X", "Y", "split", "source")


def save_dataset(dataset: Dataset, path: str | os.PathLike[str]) -> None:
    """Write a dataset to one ``.npz`` file, atomically (see the module notes)."""
    arrays = {name: getattr(dataset, name) for name in _ARRAYS}
    arrays.update(dataset.standardisation.arrays())
    arrays["metadata"] = np.array(json.dumps(dataset.metadata()))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a dataset written by :func:`save_dataset`.

    Raises:
        DatasetError: ``"<path>: <what is wrong>"`` for a missing, unreadable, corrupt or
            foreign file, an unsupported version or inconsistent arrays.
    """
    path = Path(path)
    arrays, meta = read_tagged_npz(
        path, MAX_DATASET_BYTES, "dataset", FORMAT, FORMAT_VERSION, DatasetError
    )
    try:
        std = Standardisation.from_arrays(arrays)
        for name in _ARRAYS:
            arrays[name]  # noqa: B018 - presence check
        sources = tuple(Source(**s) for s in meta["sources"])
        ds = Dataset(
            kind=Kind(meta["kind"]),
            stage=str(meta["stage"]),
            layout=str(meta["layout"]),
            feature_names=tuple(meta["feature_names"]),
            target_names=tuple(meta["target_names"]),
            X=np.asarray(arrays["X"], dtype=np.float64),
            Y=np.asarray(arrays["Y"], dtype=np.float64),
            split=np.asarray(arrays["split"], dtype=np.int8),
            source=np.asarray(arrays["source"], dtype=np.int32),
            standardisation=std,
            sources=sources,
            predictor=meta.get("predictor"),
            info=dict(meta.get("info") or {}),
        )
    except KeyError as exc:
        raise DatasetError(f"{path}: missing {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: bad metadata ({_first_line(exc)})") from None
    _check_shapes(path, ds)
    return ds


def _check_shapes(path: Path, ds: Dataset) -> None:
    N, F, O = ds.X.shape[0], len(ds.feature_names), len(ds.target_names)
    checks = {
        "X": (ds.X.shape, (N, F)),
        "Y": (ds.Y.shape, (N, O)),
        "split": (ds.split.shape, (N,)),
        "source": (ds.source.shape, (N,)),
        "std.x_mean": (ds.standardisation.x_mean.shape, (F,)),
        "std.x_std": (ds.standardisation.x_std.shape, (F,)),
        "std.y_mean": (ds.standardisation.y_mean.shape, (O,)),
        "std.y_std": (ds.standardisation.y_std.shape, (O,)),
    }
    for name, (got, want) in checks.items():
        if got != want:
            raise DatasetError(f"{path}: array {name!r} has shape {got}, expected {want}")
    for name, arr in (("X", ds.X), ("Y", ds.Y)):
        bad = ~np.isfinite(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise DatasetError(f"{path}: array {name!r} row {row} holds NaN or inf")
    if N and (ds.split.min() < 0 or ds.split.max() > 2):
        raise DatasetError(f"{path}: split codes must be 0, 1 or 2")
    if N and (ds.source.min() < 0 or ds.source.max() >= len(ds.sources)):
        raise DatasetError(f"{path}: source index out of range")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
