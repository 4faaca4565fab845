"""Learning datasets: recorded episodes -> (X, Y) with train / val / test splits.

Three kinds of dataset, one per learned module (SPEC §5-§7, §9):

- ``policy`` (stages ``AB``, ``D``, ``KL``, ``Lab``): X = the force features of SPEC §5 in the
  stage's layout (13 values for AB and D, 15 for KL and Lab), Y = the acceleration the expert
  commanded, ``a_R`` (3) m/s². One sample per frame ``0 .. T-2`` (the last frame has no
  command). The goal feature ``f_g`` uses the path predictor's prediction 1 s ahead: constant
  velocity by default, or a learned predictor (recorded in :attr:`Dataset.predictor`).
- ``predictor`` (stage ``paths``, SPEC §6): X = the last ``window`` (10) per-frame increments of
  the companion's position along one horizontal axis, m; Y = its displacement along that axis
  over the next ``horizon_frames`` (30) frames, m. Samples come from a sliding window over each
  trajectory separately (never across two), x samples then y samples of each trajectory.
- ``collision`` (stage ``collision``, SPEC §7): X = ``[F_o(3), v_R(3)]`` per frame (the full 3-D
  object repulsive force and the drone's velocity); Y = 1 for the last ``label_frames`` (30)
  frames of a trajectory that ended in a collision, else 0.

Splits are by whole trajectory (SPEC §3): each episode goes to the split that holds its
environment index (:func:`nasfm.world.splits.split_indices` of ``env.meta.type``). The
standardisation statistics (mean and standard deviation of X, and of Y for the regressors) come
from the train split only and are stored with the data.

On disk a dataset is ONE ``.npz`` file (written atomically) holding the arrays ``X``, ``Y``,
``split``, ``source``, the standardisation arrays and a JSON document ``metadata`` (kind, stage,
layout, feature and target names, the source episodes with their SHA-256 hashes, the predictor,
the feature parameters). No pickled objects: it loads with ``allow_pickle=False``. A file that
cannot be read raises :class:`DatasetError` with the one-line message ``"<path>: <what>"``.
"""

from ...stages import ModelKind as Kind
from .build import (
    VISITED_EVERY,
    build_collision_dataset,
    build_dataset,
    build_path_dataset,
    build_policy_dataset,
    visited_collision_samples,
    with_layout,
    with_visited_states,
)
from .files import load_dataset, save_dataset
from .records import (
    COLLISION_FEATURES,
    COLLISION_LAYOUT,
    FORMAT,
    FORMAT_VERSION,
    PARTS,
    PATH_LAYOUT,
    POLICY_TARGETS,
    Dataset,
    DatasetError,
    Source,
    Standardisation,
    episode_sha256,
    path_feature_names,
)

__all__ = [
    "VISITED_EVERY",
    "COLLISION_FEATURES",
    "COLLISION_LAYOUT",
    "FORMAT",
    "FORMAT_VERSION",
    "PARTS",
    "PATH_LAYOUT",
    "POLICY_TARGETS",
    "Dataset",
    "DatasetError",
    "Kind",
    "Source",
    "Standardisation",
    "build_collision_dataset",
    "build_dataset",
    "build_path_dataset",
    "build_policy_dataset",
    "episode_sha256",
    "load_dataset",
    "path_feature_names",
    "save_dataset",
    "visited_collision_samples",
    "with_layout",
    "with_visited_states",
]
