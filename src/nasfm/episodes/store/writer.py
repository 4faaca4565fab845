"""Writing an episode file: the episode checked, turned into its Arrow table, saved atomically."""

from __future__ import annotations

import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ...io_utils import atomic_path
from ...sim.episode import Episode
from ...sim.state import Outcome
from ...world.spec import dump_env
from .schema import (
    _BASE_COLUMNS,
    _BRAKING,
    _DRONE_ACC,
    _DRONE_POS,
    _DRONE_VEL,
    _KEY_CONTROLLER,
    _KEY_DT,
    _KEY_ENV,
    _KEY_OUTCOME,
    _KEY_PEOPLE,
    _KEY_SEED,
    _KEY_VERSION,
    SCHEMA_VERSION,
    _person_columns,
)
from .sensed import sensed_columns


def _check_episode(ep: Episode) -> None:
    T = ep.drone_pos.shape[0]
    if T == 0:
        raise ValueError("episode holds no frames: a file of 0 rows could not be read back")
    expected = {
        "drone_pos": (ep.drone_pos, (T, 3)),
        "drone_vel": (ep.drone_vel, (T, 3)),
        "drone_acc": (ep.drone_acc, (T, 3)),
        "contact": (ep.contact, (T,)),
    }
    for name, (arr, shape) in expected.items():
        if arr.shape != shape:
            raise ValueError(f"episode.{name}: shape {arr.shape}, expected {shape}")
    if ep.people_pos.ndim != 3 or ep.people_pos.shape[0] != T or ep.people_pos.shape[2] != 2:
        raise ValueError(f"episode.people_pos: shape {ep.people_pos.shape}, expected ({T}, P, 2)")
    if ep.people_pos.shape[1] < 1:
        raise ValueError("episode.people_pos: holds no companion (P = 0)")
    if ep.people_vel.shape != ep.people_pos.shape:
        raise ValueError(
            f"episode.people_vel: shape {ep.people_vel.shape}, expected {ep.people_pos.shape}"
        )


def _episode_table(ep: Episode) -> pa.Table:
    """The Arrow table of an episode: the schema of the package docstring."""
    _check_episode(ep)
    T, P = ep.people_pos.shape[:2]
    f64 = np.float64
    values: dict[str, np.ndarray] = {
        "frame": np.arange(T, dtype=np.int32),
        "time": ep.time.astype(f64),
    }
    drone = ((_DRONE_POS, ep.drone_pos), (_DRONE_VEL, ep.drone_vel), (_DRONE_ACC, ep.drone_acc))
    for group, arr in drone:
        for k, name in enumerate(group):
            values[name] = np.asarray(arr[:, k], dtype=f64)
    values["companion_x"] = np.asarray(ep.people_pos[:, 0, 0], dtype=f64)
    values["companion_y"] = np.asarray(ep.people_pos[:, 0, 1], dtype=f64)
    values["companion_vx"] = np.asarray(ep.people_vel[:, 0, 0], dtype=f64)
    values["companion_vy"] = np.asarray(ep.people_vel[:, 0, 1], dtype=f64)
    values["metric"] = np.asarray(ep.metric, dtype=f64).reshape(T)
    values["contact"] = np.asarray(ep.contact, dtype=np.int8)

    columns = list(_BASE_COLUMNS)
    for i in range(1, P):
        cols = _person_columns(i)
        columns += cols
        parts = (ep.people_pos[:, i, 0], ep.people_pos[:, i, 1])
        parts += (ep.people_vel[:, i, 0], ep.people_vel[:, i, 1])
        for (name, _, _), part in zip(cols, parts, strict=True):
            values[name] = np.asarray(part, dtype=f64)
    if ep.braking is not None:
        columns.append(_BRAKING)
        values["braking"] = np.asarray(ep.braking, dtype=f64).reshape(T)

    fields = [
        pa.field(name, typ, nullable=False, metadata={"unit": unit} if unit else None)
        for name, typ, unit in columns
    ]
    metadata = {
        _KEY_VERSION: str(SCHEMA_VERSION),
        _KEY_ENV: dump_env(ep.env),
        _KEY_CONTROLLER: ep.controller,
        _KEY_OUTCOME: Outcome(ep.outcome).name,
        _KEY_SEED: json.dumps(None if ep.seed is None else int(ep.seed)),
        _KEY_PEOPLE: str(P),
        _KEY_DT: repr(float(ep.dt)),
    }
    arrays = [pa.array(values[name], type=typ) for name, typ, _ in columns]
    if ep.sensed is not None:
        for field, arr in sensed_columns(ep.sensed, T):
            fields.append(field)
            arrays.append(arr)
    schema = pa.schema(fields, metadata=metadata)
    return pa.Table.from_arrays(arrays, schema=schema)


def save_episode(ep: Episode, path: str | os.PathLike[str]) -> None:
    """Write an episode to a Parquet file, atomically (a temporary file renamed when whole).

    Args:
        ep: the episode.
        path: the file to write (conventionally ``*.parquet``); parent folders are made.
    """
    table = _episode_table(ep)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
