"""Episodes on disk: one Parquet file per episode, with a documented schema.

An episode file holds one row per frame (30 Hz by default, frame ``t`` at time ``t * dt``).
Columns, in this order (world frame, z up; SI units):

=====================  ========  ====  ==================================================
column                 type      unit  meaning
=====================  ========  ====  ==================================================
``frame``              int32     –     frame index, 0 .. T-1
``time``               float64   s     ``frame * dt``
``drone_x/y/z``        float64   m     drone position
``drone_vx/vy/vz``     float64   m/s   drone velocity
``drone_ax/ay/az``     float64   m/s²  acceleration commanded in this frame (0 in the last)
``companion_x/y``      float64   m     companion (person 0) position on the ground
``companion_vx/vy``    float64   m/s   companion velocity
``metric``             float64   –     proxemic score of the frame, in [0, 1] (SPEC §8),
                                       as computed when the file was written
``contact``            int8      –     :class:`~nasfm.sim.state.Contact` bits: what the
                                       drone touched on arriving in this frame
``person{i}_x/y``      float64   m     bot ``i`` position on the ground, ``i = 1 .. P-1``
``person{i}_vx/vy``    float64   m/s   bot ``i`` velocity
``braking``            float64   m/s²  optional (flown over a safety filter): how far the
                                       filter raised the frame's command (0: untouched)
=====================  ========  ====  ==================================================

Bots are flat columns, one group of four per bot (``person1_x, person1_y,
person1_vx, person1_vy, person2_x, ...``), so that any Parquet reader (pandas,
DuckDB, polars) sees plain numbers. Person indices match ``Episode.people_pos``:
person 0 is the companion (the ``companion_*`` columns). Every column carries its
unit in its field metadata (key ``unit``).

File-level metadata (Parquet schema metadata, UTF-8 strings):

- ``nasfm.schema_version``: ``"1"``; a reader refuses any other version;
- ``nasfm.env``: the environment as YAML text (:func:`nasfm.world.spec.dump_env`);
- ``nasfm.controller``: the controller's name;
- ``nasfm.outcome``: the :class:`~nasfm.sim.state.Outcome` name (e.g. ``REACHED``);
- ``nasfm.seed``: the controller's seed as JSON (an integer or ``null``);
- ``nasfm.people``: ``P``, the number of people (companion included);
- ``nasfm.dt``: the simulation step in seconds (information only).

:func:`load_episode` rebuilds the :class:`~nasfm.sim.episode.Episode` exactly
(every array bit for bit, the same environment); the stored ``metric`` column is
for quick queries and is not read back (the episode recomputes it from the
positions). A file that cannot be read raises :class:`StoreError` whose one-line
message is ``"<path>: <what is wrong>"``: also a file above :data:`MAX_EPISODE_BYTES`,
one with no rows, a ``nasfm.people`` that is not ``1 +`` the environment's bots (or above
:data:`~nasfm.world.spec.MAX_BOTS` ``+ 1``, checked before anything is allocated), and
positions, velocities or accelerations that are not finite or beyond
:data:`~nasfm.world.spec.MAX_COORD` m (resp. :data:`MAX_EPISODE_SPEED` m/s,
:data:`MAX_EPISODE_ACCEL` m/s²).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import SimParams
from ..io_utils import atomic_path
from ..loaders import check_file, load_yaml
from ..sim.episode import Episode
from ..sim.state import Contact, Outcome
from ..world.metric import MetricParams
from ..world.spec import MAX_BOTS, MAX_COORD, EnvFileError, dump_env, parse_env

__all__ = [
    "SCHEMA_VERSION",
    "StoreError",
    "episode_summary",
    "load_episode",
    "read_episode_table",
    "save_episode",
]

#: Version of the episode file layout written by :func:`save_episode`.
SCHEMA_VERSION = 1
#: Largest episode file read, bytes (an hour with 200 bots is about 0.4 GB uncompressed).
MAX_EPISODE_BYTES = 1_000_000_000
#: Largest speed (m/s) and acceleration (m/s²) accepted in an episode file.
MAX_EPISODE_SPEED = 1000.0
MAX_EPISODE_ACCEL = 1.0e6

_KEY_VERSION = "nasfm.schema_version"
_KEY_ENV = "nasfm.env"
_KEY_CONTROLLER = "nasfm.controller"
_KEY_OUTCOME = "nasfm.outcome"
_KEY_SEED = "nasfm.seed"
_KEY_PEOPLE = "nasfm.people"
_KEY_DT = "nasfm.dt"
_DT = SimParams().dt  # s, of files written before the time step was stored

_F64 = pa.float64()

# (name, arrow type, unit) of the columns every episode file has, in order.
_BASE_COLUMNS: tuple[tuple[str, pa.DataType, str], ...] = (
    ("frame", pa.int32(), ""),
    ("time", _F64, "s"),
    ("drone_x", _F64, "m"),
    ("drone_y", _F64, "m"),
    ("drone_z", _F64, "m"),
    ("drone_vx", _F64, "m/s"),
    ("drone_vy", _F64, "m/s"),
    ("drone_vz", _F64, "m/s"),
    ("drone_ax", _F64, "m/s^2"),
    ("drone_ay", _F64, "m/s^2"),
    ("drone_az", _F64, "m/s^2"),
    ("companion_x", _F64, "m"),
    ("companion_y", _F64, "m"),
    ("companion_vx", _F64, "m/s"),
    ("companion_vy", _F64, "m/s"),
    ("metric", _F64, ""),
    ("contact", pa.int8(), ""),
)

#: The optional column of an episode flown over a safety filter (Episode.braking).
_BRAKING = ("braking", _F64, "m/s^2")

_DRONE_POS = ("drone_x", "drone_y", "drone_z")
_DRONE_VEL = ("drone_vx", "drone_vy", "drone_vz")
_DRONE_ACC = ("drone_ax", "drone_ay", "drone_az")


def _person_columns(i: int) -> tuple[tuple[str, pa.DataType, str], ...]:
    """Columns of person ``i`` (a bot, ``i >= 1``): x, y (m), vx, vy (m/s)."""
    return (
        (f"person{i}_x", _F64, "m"),
        (f"person{i}_y", _F64, "m"),
        (f"person{i}_vx", _F64, "m/s"),
        (f"person{i}_vy", _F64, "m/s"),
    )


class StoreError(ValueError):
    """An episode file that cannot be read; the message is ``"<path>: <what is wrong>"``."""


# ----------------------------------------------------------------------------- writing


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
    """The Arrow table of an episode: the schema of the module docstring."""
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
    schema = pa.schema(fields, metadata=metadata)
    arrays = [pa.array(values[name], type=typ) for name, typ, _ in columns]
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


# ----------------------------------------------------------------------------- reading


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
        nulls = table.column(name).null_count
        if nulls:
            raise StoreError(f"{path}: column {name!r} has {nulls} missing values")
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
            col = np.asarray(table.column(name).to_numpy(), dtype=np.float64)
            bad = ~(np.abs(col) <= limit)  # NaN compares False: bad too
            if bad.any():
                row = int(np.argmax(bad))
                raise StoreError(
                    f"{path}: column {name!r} row {row}: {float(col[row])!r} is not a finite value "
                    f"within ±{limit:g} {unit}"
                )


def _column(table: pa.Table, name: str, dtype: type) -> np.ndarray:
    return np.asarray(table.column(name).to_numpy(), dtype=dtype)


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Read an episode written by :func:`save_episode`, exactly as it was saved.

    Raises:
        StoreError: ``"<path>: <what is wrong>"`` (see :func:`read_episode_table`),
            also for bad metadata (environment, outcome, seed).
    """
    path = Path(path)
    table = read_episode_table(path)
    meta = _metadata(table)

    env_data = load_yaml(meta[_KEY_ENV], f"{path}: {_KEY_ENV}", StoreError)
    try:
        env = parse_env(env_data, source=f"{path}: {_KEY_ENV}")
    except EnvFileError as exc:
        raise StoreError(str(exc)) from None
    P = _people_count(path, meta)
    if 1 + len(env.bots) != P:
        raise StoreError(
            f"{path}: {_KEY_PEOPLE}: {P} people, but its environment has the companion and "
            f"{len(env.bots)} bot(s)"
        )
    _check_values(path, table, P)
    try:
        outcome = Outcome[meta[_KEY_OUTCOME]]
    except KeyError:
        raise StoreError(
            f"{path}: {_KEY_OUTCOME}: unknown outcome {meta[_KEY_OUTCOME]!r}"
        ) from None
    try:
        seed = json.loads(meta[_KEY_SEED])
    except json.JSONDecodeError:
        seed = ""
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise StoreError(f"{path}: {_KEY_SEED}: {meta[_KEY_SEED]!r} is not an integer or null")

    try:
        dt = float(meta.get(_KEY_DT, repr(_DT)))
    except ValueError:
        raise StoreError(f"{path}: {_KEY_DT}: {meta[_KEY_DT]!r} is not a number") from None
    if not (math.isfinite(dt) and dt > 0):
        raise StoreError(f"{path}: {_KEY_DT}: {dt!r} is not a positive time step")

    frame = _column(table, "frame", np.int64)
    if not np.array_equal(frame, np.arange(frame.size)):
        raise StoreError(f"{path}: column 'frame' is not 0, 1, ..., T-1")

    def stack(names: tuple[str, ...]) -> np.ndarray:
        return np.stack([_column(table, n, np.float64) for n in names], axis=1)

    T = table.num_rows
    people_pos = np.empty((T, P, 2), dtype=np.float64)
    people_vel = np.empty((T, P, 2), dtype=np.float64)
    people_pos[:, 0] = stack(("companion_x", "companion_y"))
    people_vel[:, 0] = stack(("companion_vx", "companion_vy"))
    for i in range(1, P):
        x, y, vx, vy = (c[0] for c in _person_columns(i))
        people_pos[:, i] = stack((x, y))
        people_vel[:, i] = stack((vx, vy))

    return Episode(
        env=env,
        controller=meta[_KEY_CONTROLLER],
        outcome=outcome,
        drone_pos=stack(_DRONE_POS),
        drone_vel=stack(_DRONE_VEL),
        drone_acc=stack(_DRONE_ACC),
        people_pos=people_pos,
        people_vel=people_vel,
        contact=_column(table, "contact", np.int8),
        seed=seed,
        dt=dt,
        braking=_braking(path, table),
    )


def _braking(path: Path, table: pa.Table) -> np.ndarray | None:
    """The optional ``braking`` column (finite, ≥ 0 and within the episode's accelerations)."""
    if "braking" not in table.column_names:
        return None
    col = table.column("braking")
    if col.null_count:
        raise StoreError(f"{path}: column 'braking' has {col.null_count} missing values")
    braking = np.asarray(col.to_numpy(), dtype=np.float64)
    bad = ~((braking >= 0.0) & (braking <= MAX_EPISODE_ACCEL))
    if bad.any():
        row = int(np.argmax(bad))
        raise StoreError(
            f"{path}: column 'braking' row {row}: {float(braking[row])!r} is not within "
            f"0–{MAX_EPISODE_ACCEL:g} m/s^2"
        )
    return braking


# ----------------------------------------------------------------------------- summary


def episode_summary(ep: Episode, personal_space_m: float | None = None) -> dict[str, Any]:
    """Per-episode figures (SPEC §8), as flat plain Python values (JSON- and table-ready).

    Each frame stands for one step of ``ep.dt``, so durations are frame counts times ``dt``.

    Args:
        ep: the episode.
        personal_space_m: radius of the companion's personal space, m; default the
            metric's ``d_c`` (0.81 m, :class:`~nasfm.world.metric.MetricParams`).

    Returns:
        ``frames`` (int); ``duration_s`` (``frames * dt``, s); ``mean_metric`` (mean
        proxemic score, NaN without frames); ``contacts`` (contact onsets);
        ``contact_frames`` (frames in contact); ``contact_frames_obstacle``,
        ``_floor``, ``_person``, ``_bounds`` (frames touching each :class:`Contact`
        kind); ``outcome`` (name); ``controller``; ``env_type``;
        ``seed``; ``people`` (companion included); ``mean_distance_m`` and
        ``min_distance_m`` (drone to the companion's centre point, m);
        ``time_in_personal_space_s`` (time with that distance below
        ``personal_space_m``, s). Flown over a safety filter (``ep.braking``):
        ``braked_frames`` (frames whose command it raised) and ``braking_sum`` (the raises
        summed, m/s² · frames).
    """
    if personal_space_m is None:
        personal_space_m = MetricParams().d_c
    T = ep.frames
    dist = np.linalg.norm(ep.drone_pos - ep.companion_centre, axis=1)
    contact = np.asarray(ep.contact).astype(np.int64)
    kinds = [k for k in Contact if k.value != 0]
    nan = float("nan")
    return {
        "frames": int(T),
        "duration_s": float(T * ep.dt),
        "mean_metric": float(np.mean(ep.metric)) if T else nan,
        "contacts": int(ep.contacts),
        "contact_frames": int(np.count_nonzero(contact)),
        **{f"contact_frames_{k.name.lower()}": int(np.count_nonzero(contact & k)) for k in kinds},
        "outcome": Outcome(ep.outcome).name,
        "controller": ep.controller,
        "env_type": ep.env.env_type,
        "seed": ep.seed,
        "people": int(ep.people_pos.shape[1]),
        "mean_distance_m": float(dist.mean()) if T else nan,
        "min_distance_m": float(dist.min()) if T else nan,
        "time_in_personal_space_s": float(np.count_nonzero(dist < personal_space_m) * ep.dt),
        **_braking_summary(ep),
    }


def _braking_summary(ep: Episode) -> dict[str, Any]:
    if ep.braking is None:
        return {}
    return {
        "braked_frames": int(np.count_nonzero(ep.braking > 0)),
        "braking_sum": float(np.sum(ep.braking)),
    }
