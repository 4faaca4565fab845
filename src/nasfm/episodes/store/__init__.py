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
``sensed_scanned``     bool      –     optional, the four ``sensed_*`` together (flown
                                       under on-board sensing, ``+seen``): the frame
                                       holds a range scan
``sensed_hits``        list<f32> m     the scan's returns ``x, y, z, x, y, z, ...``
                                       (empty where not scanned)
``sensed_detections``  list<f32> m     the camera's detections ``x, y, ...``
``sensed_tracks``      list<f32> m     the confirmed tracks the controller was shown
=====================  ========  ====  ==================================================

The sensed layer (:class:`~nasfm.sim.episode.SensedLayer`) is in the odometry frame (the
world frame placed from the drone's own estimate); files without it load with
``Episode.sensed = None``, and a malformed one is refused naming the column (:mod:`.sensed`).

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

The package: :mod:`.schema` (the columns and keys above, the limits), :mod:`.writer`
(:func:`save_episode`), :mod:`.reader` (:func:`read_episode_table`, :func:`load_episode` and
their checks), :mod:`.sensed` (the sensed layer's columns and checks), :mod:`.summary`
(:func:`episode_summary`).
"""

from .reader import StoreError, load_episode, read_episode_table
from .schema import MAX_EPISODE_ACCEL, MAX_EPISODE_BYTES, MAX_EPISODE_SPEED, SCHEMA_VERSION
from .summary import episode_summary
from .writer import save_episode

__all__ = [
    "MAX_EPISODE_ACCEL",
    "MAX_EPISODE_BYTES",
    "MAX_EPISODE_SPEED",
    "SCHEMA_VERSION",
    "StoreError",
    "episode_summary",
    "load_episode",
    "read_episode_table",
    "save_episode",
]
