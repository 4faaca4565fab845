"""The episode file's layout: its columns in order, its metadata keys and the limits read.

The schema itself is documented in the package docstring (:mod:`nasfm.episodes.store`);
this module is the one place the writer and the reader take it from.
"""

from __future__ import annotations

import pyarrow as pa

from ...config import SimParams

#: Version of the episode file layout written by :func:`~nasfm.episodes.store.save_episode`.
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

#: The optional sensed layer (Episode.sensed): the frames scanned, then (name, values per
#: point, unit) of its three list columns (float32 points flattened, one row per frame).
_SENSED_SCANNED = ("sensed_scanned", pa.bool_(), "")
_SENSED_POINTS = (("sensed_hits", 3, "m"), ("sensed_detections", 2, "m"), ("sensed_tracks", 2, "m"))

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
