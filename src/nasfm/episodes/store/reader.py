"""Reading an episode file: the table and its checks, then the episode rebuilt bit for bit."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ...loaders import check_file, load_yaml
from ...sim.episode import Episode
from ...sim.state import Outcome
from ...world.spec import MAX_BOTS, MAX_COORD, EnvFileError, EnvSpec, parse_env
from .schema import (
    _BASE_COLUMNS,
    _DRONE_ACC,
    _DRONE_POS,
    _DRONE_VEL,
    _DT,
    _KEY_CONTROLLER,
    _KEY_DT,
    _KEY_ENV,
    _KEY_OUTCOME,
    _KEY_PEOPLE,
    _KEY_SEED,
    _KEY_VERSION,
    MAX_EPISODE_ACCEL,
    MAX_EPISODE_BYTES,
    MAX_EPISODE_SPEED,
    SCHEMA_VERSION,
    _person_columns,
)
from .sensed import read_sensed


class StoreError(ValueError):
    """An episode file that cannot be read; the message is ``"<path>: <what is wrong>"``."""


def _reason(exc: BaseException, path: Path) -> str:
    """The first line of an exception's message, without pyarrow's repetition of the path."""
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    head, sep, tail = line.partition(f"'{path}': ")
    return tail if sep else line


def read_episode_table(path: str | os.PathLike[str]) -> pa.Table:
    """Read an episode file as an Arrow table, checking its version and columns.

    The table keeps the file-level metadata (``table.schema.metadata``, bytes keys).

    Raises:
        StoreError: missing or unreadable file, not a Parquet file, not a NASFM
            episode, unsupported schema version, missing column.
    """
    path = Path(path)
    check_file(path, MAX_EPISODE_BYTES, StoreError)
    try:
        table = pq.read_table(path)
    except OSError as exc:
        if isinstance(exc, pa.ArrowException):
            raise StoreError(f"{path}: not a Parquet file ({_reason(exc, path)})") from None
        raise StoreError(f"{path}: cannot read: {exc.strerror or _reason(exc, path)}") from None
    except pa.ArrowException as exc:
        raise StoreError(f"{path}: not a Parquet file ({_reason(exc, path)})") from None

    meta = _metadata(table)
    version = meta.get(_KEY_VERSION)
    if version is None:
        raise StoreError(f"{path}: not a NASFM episode file (no {_KEY_VERSION} in its metadata)")
    if version != str(SCHEMA_VERSION):
        raise StoreError(
            f"{path}: schema version {version!r} is not supported "
            f"(this nasfm reads version {SCHEMA_VERSION})"
        )
    for key in (_KEY_ENV, _KEY_CONTROLLER, _KEY_OUTCOME, _KEY_SEED, _KEY_PEOPLE):
        if key not in meta:
            raise StoreError(f"{path}: missing metadata key {key!r}")
    P = _people_count(path, meta)
    if table.num_rows == 0:
        raise StoreError(f"{path}: holds no frames (0 rows)")
    names = set(table.column_names)
    required = [c[0] for c in _BASE_COLUMNS]
    for i in range(1, P):
        required += [c[0] for c in _person_columns(i)]
    for name in required:
        if name not in names:
            raise StoreError(f"{path}: missing column {name!r}")
        _refuse_nulls(path, table, name)
    return table


def _metadata(table: pa.Table) -> dict[str, str]:
    raw = table.schema.metadata or {}
    return {k.decode("utf-8", "replace"): v.decode("utf-8", "replace") for k, v in raw.items()}


def _people_count(path: Path, meta: dict[str, str]) -> int:
    text = meta[_KEY_PEOPLE]
    P = int(text) if text.isdigit() and len(text) <= 18 else 0
    if P < 1:
        raise StoreError(f"{path}: {_KEY_PEOPLE}: {text!r} is not a positive integer")
    if P > MAX_BOTS + 1:
        raise StoreError(
            f"{path}: {_KEY_PEOPLE}: {P} people is more than the maximum {MAX_BOTS + 1} "
            "(the companion and the bots)"
        )
    return P


def _limits(P: int) -> list[tuple[tuple[str, ...], float, str]]:
    """(columns, largest magnitude, unit) that :func:`_check_values` checks."""
    pos = ["drone_x", "drone_y", "drone_z", "companion_x", "companion_y"]
    vel = ["drone_vx", "drone_vy", "drone_vz", "companion_vx", "companion_vy"]
    for i in range(1, P):
        x, y, vx, vy = (c[0] for c in _person_columns(i))
        pos += [x, y]
        vel += [vx, vy]
    return [
        (tuple(pos), MAX_COORD, "m"),
        (tuple(vel), MAX_EPISODE_SPEED, "m/s"),
        (_DRONE_ACC, MAX_EPISODE_ACCEL, "m/s^2"),
    ]


def _check_values(path: Path, table: pa.Table, P: int) -> None:
    """Refuse NaN, infinities and absurd magnitudes (which overflow the metric and the plots)."""
    for names, limit, unit in _limits(P):
        for name in names:
            col = _column(table, name, np.float64)
            bad = ~(np.abs(col) <= limit)  # NaN compares False: bad too
            _refuse_rows(path, name, col, bad, f"a finite value within ±{limit:g} {unit}")


def _refuse_nulls(path: Path, table: pa.Table, name: str) -> None:
    nulls = table.column(name).null_count
    if nulls:
        raise StoreError(f"{path}: column {name!r} has {nulls} missing values")


def _refuse_rows(path: Path, name: str, col: np.ndarray, bad: np.ndarray, expected: str) -> None:
    """Name the first row of ``bad`` (if any) and what its value should have been."""
    if bad.any():
        row = int(np.argmax(bad))
        value = float(col[row])
        raise StoreError(f"{path}: column {name!r} row {row}: {value!r} is not {expected}")


def _column(table: pa.Table, name: str, dtype: type) -> np.ndarray:
    return np.asarray(table.column(name).to_numpy(), dtype=dtype)


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Read an episode written by :func:`~nasfm.episodes.store.save_episode`, exactly as saved.

    Raises:
        StoreError: ``"<path>: <what is wrong>"`` (see :func:`read_episode_table`),
            also for bad metadata (environment, outcome, seed).
    """
    path = Path(path)
    table = read_episode_table(path)
    meta = _metadata(table)
    env = _environment(path, meta)
    P = _people_count(path, meta)
    if 1 + len(env.bots) != P:
        raise StoreError(
            f"{path}: {_KEY_PEOPLE}: {P} people, but its environment has the companion and "
            f"{len(env.bots)} bot(s)"
        )
    _check_values(path, table, P)
    outcome = _outcome(path, meta)
    seed = _seed(path, meta)
    dt = _time_step(path, meta)
    frame = _column(table, "frame", np.int64)
    if not np.array_equal(frame, np.arange(frame.size)):
        raise StoreError(f"{path}: column 'frame' is not 0, 1, ..., T-1")
    people_pos, people_vel = _people(table, P)
    return Episode(
        env=env,
        controller=meta[_KEY_CONTROLLER],
        outcome=outcome,
        drone_pos=_stack(table, _DRONE_POS),
        drone_vel=_stack(table, _DRONE_VEL),
        drone_acc=_stack(table, _DRONE_ACC),
        people_pos=people_pos,
        people_vel=people_vel,
        contact=_column(table, "contact", np.int8),
        seed=seed,
        dt=dt,
        braking=_braking(path, table),
        sensed=_sensed(path, table),
    )


def _environment(path: Path, meta: dict[str, str]) -> EnvSpec:
    """The environment stored in the metadata (``nasfm.env``, YAML)."""
    env_data = load_yaml(meta[_KEY_ENV], f"{path}: {_KEY_ENV}", StoreError)
    try:
        return parse_env(env_data, source=f"{path}: {_KEY_ENV}")
    except EnvFileError as exc:
        raise StoreError(str(exc)) from None


def _outcome(path: Path, meta: dict[str, str]) -> Outcome:
    try:
        return Outcome[meta[_KEY_OUTCOME]]
    except KeyError:
        raise StoreError(
            f"{path}: {_KEY_OUTCOME}: unknown outcome {meta[_KEY_OUTCOME]!r}"
        ) from None


def _seed(path: Path, meta: dict[str, str]) -> int | None:
    try:
        seed = json.loads(meta[_KEY_SEED])
    except json.JSONDecodeError:
        seed = ""
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise StoreError(f"{path}: {_KEY_SEED}: {meta[_KEY_SEED]!r} is not an integer or null")
    return seed


def _time_step(path: Path, meta: dict[str, str]) -> float:
    """``nasfm.dt``, s (the default step for files written before it was stored)."""
    try:
        dt = float(meta.get(_KEY_DT, repr(_DT)))
    except ValueError:
        raise StoreError(f"{path}: {_KEY_DT}: {meta[_KEY_DT]!r} is not a number") from None
    if not (math.isfinite(dt) and dt > 0):
        raise StoreError(f"{path}: {_KEY_DT}: {dt!r} is not a positive time step")
    return dt


def _stack(table: pa.Table, names: tuple[str, ...]) -> np.ndarray:
    """(T, len(names)) float64: the columns side by side."""
    return np.stack([_column(table, n, np.float64) for n in names], axis=1)


def _people(table: pa.Table, P: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (T, P, 2) of the companion (person 0) and the bots."""
    T = table.num_rows
    people_pos = np.empty((T, P, 2), dtype=np.float64)
    people_vel = np.empty((T, P, 2), dtype=np.float64)
    people_pos[:, 0] = _stack(table, ("companion_x", "companion_y"))
    people_vel[:, 0] = _stack(table, ("companion_vx", "companion_vy"))
    for i in range(1, P):
        x, y, vx, vy = (c[0] for c in _person_columns(i))
        people_pos[:, i] = _stack(table, (x, y))
        people_vel[:, i] = _stack(table, (vx, vy))
    return people_pos, people_vel


def _sensed(path: Path, table: pa.Table):
    """The optional sensed layer (:mod:`.sensed`); None in files without one."""
    try:
        return read_sensed(path, table)
    except ValueError as exc:
        raise StoreError(str(exc)) from None


def _braking(path: Path, table: pa.Table) -> np.ndarray | None:
    """The optional ``braking`` column (finite, ≥ 0 and within the episode's accelerations)."""
    if "braking" not in table.column_names:
        return None
    _refuse_nulls(path, table, "braking")
    braking = _column(table, "braking", np.float64)
    bad = ~((braking >= 0.0) & (braking <= MAX_EPISODE_ACCEL))
    _refuse_rows(path, "braking", braking, bad, f"within 0–{MAX_EPISODE_ACCEL:g} m/s^2")
    return braking
