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

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import FeatureParams
from ..episodes.store import load_episode
from ..io_utils import atomic_path, file_sha256
from ..loaders import InputError, read_npz
from ..perception.features import (
    LAYOUTS,
    ConstantVelocityPredictor,
    PathPredictor,
    episode_features,
    episode_world,
    obstacle_force,
)
from ..perception.predictor import increment_windows
from ..sim.episode import Episode
from ..sim.state import Outcome, take
from ..stages import STAGES, get_stage, policy_stage
from ..stages import ModelKind as Kind
from ..world.spec import dump_env
from ..world.splits import split_indices

__all__ = [
    "COLLISION_FEATURES",
    "FORMAT",
    "FORMAT_VERSION",
    "PARTS",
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
]

#: The ``format`` and ``version`` fields of a dataset file's metadata.
FORMAT = "nasfm.dataset"
FORMAT_VERSION = 1

#: Split names, in the order of their codes in :attr:`Dataset.split` (0, 1, 2).
PARTS: tuple[str, str, str] = ("train", "val", "test")


#: Layout names of the predictor and collision datasets (policies use features.LAYOUTS).
PATH_LAYOUT = STAGES["paths"].layout
COLLISION_LAYOUT = STAGES["collision"].layout

#: Columns of the collision detector's input (the same names as features.LAYOUTS).
COLLISION_FEATURES: tuple[str, ...] = ("fo_x", "fo_y", "fo_z", "v_x", "v_y", "v_z")
POLICY_TARGETS: tuple[str, ...] = ("a_x", "a_y", "a_z")

#: Below this a standard deviation counts as zero and is replaced by 1 (a constant column).
_MIN_STD = 1e-12


#: Largest dataset file read, and largest size of its arrays once unpacked, bytes.
MAX_DATASET_BYTES = 8_000_000_000


class DatasetError(InputError):
    """A dataset file that cannot be read; the message is ``"<path>: <what is wrong>"``."""


def path_feature_names(window: int) -> tuple[str, ...]:
    """``("inc_1", ..., "inc_<window>")``: oldest to newest increment."""
    return tuple(f"inc_{k}" for k in range(1, window + 1))


# ----------------------------------------------------------------------------- records


@dataclasses.dataclass(frozen=True)
class Standardisation:
    """Per-column mean and standard deviation of X and Y, from the train split.

    ``x_mean``, ``x_std``: (F,); ``y_mean``, ``y_std``: (O,). A column whose standard deviation
    is (numerically) zero gets std 1. A classifier's targets are not standardised (mean 0, std 1).
    """

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    @classmethod
    def fit(cls, X: np.ndarray, Y: np.ndarray, standardise_y: bool = True) -> Standardisation:
        """Statistics of ``X`` (N, F) and ``Y`` (N, O); zero mean and unit std if N = 0."""
        X = np.asarray(X, dtype=np.float64)
        Y = np.asarray(Y, dtype=np.float64)

        def stats(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if A.shape[0] == 0:
                return np.zeros(A.shape[1]), np.ones(A.shape[1])
            mean, std = A.mean(axis=0), A.std(axis=0)
            return mean, np.where(std > _MIN_STD, std, 1.0)

        x_mean, x_std = stats(X)
        if standardise_y:
            y_mean, y_std = stats(Y)
        else:
            y_mean, y_std = np.zeros(Y.shape[1]), np.ones(Y.shape[1])
        return cls(x_mean, x_std, y_mean, y_std)

    def x(self, X: np.ndarray) -> np.ndarray:
        """Standardised inputs, (N, F)."""
        return (np.asarray(X, dtype=np.float64) - self.x_mean) / self.x_std

    def y(self, Y: np.ndarray) -> np.ndarray:
        """Standardised targets, (N, O)."""
        return (np.asarray(Y, dtype=np.float64) - self.y_mean) / self.y_std

    def y_inverse(self, Ys: np.ndarray) -> np.ndarray:
        """Targets back in their units, (N, O)."""
        return np.asarray(Ys, dtype=np.float64) * self.y_std + self.y_mean

    def arrays(self, prefix: str = "std.") -> dict[str, np.ndarray]:
        """The four arrays, keyed ``<prefix>x_mean`` etc. (for ``.npz`` files)."""
        return {prefix + f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_arrays(cls, arrays: Any, prefix: str = "std.") -> Standardisation:
        """Inverse of :meth:`arrays`; ``arrays`` is any mapping (an opened ``.npz``)."""
        return cls(
            **{
                f.name: np.asarray(arrays[prefix + f.name], dtype=np.float64)
                for f in dataclasses.fields(cls)
            }
        )


@dataclasses.dataclass(frozen=True)
class Source:
    """One episode a dataset was built from."""

    name: str  # the episode file's path, or the environment's name for an in-memory episode
    sha256: str  # of the file's bytes (a file) or of the episode's content (in memory)
    env_type: str
    index: int
    split: str  # "train", "val" or "test"
    frames: int
    samples: int

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Samples ``X -> Y`` of one learned module, with their splits and provenance.

    Attributes:
        kind: ``"policy"``, ``"predictor"`` or ``"collision"``.
        stage: ``"AB"``, ``"D"``, ``"KL"``, ``"Lab"``, ``"paths"`` or ``"collision"``.
        layout: the input layout: ``"vertical"`` (13) or ``"full"`` (15) for policies,
            ``"increments"`` for the predictor, ``"collision"`` for the collision detector.
        feature_names: (F,) the names of X's columns.
        target_names: (O,) the names of Y's columns.
        X: (N, F) float64 inputs, in their units (not standardised).
        Y: (N, O) float64 targets, in their units (0/1 for the collision detector).
        split: (N,) int8, 0 train, 1 val, 2 test (:data:`PARTS`).
        source: (N,) int32, index into ``sources`` of the episode each sample came from.
        standardisation: the train split's statistics.
        sources: the episodes, in the order of ``source``.
        predictor: which path predictor fed ``f_g`` (policies; ``None`` otherwise).
        info: construction parameters (feature parameters, window, horizon, label frames).
    """

    kind: str
    stage: str
    layout: str
    feature_names: tuple[str, ...]
    target_names: tuple[str, ...]
    X: np.ndarray
    Y: np.ndarray
    split: np.ndarray
    source: np.ndarray
    standardisation: Standardisation
    sources: tuple[Source, ...]
    predictor: dict[str, Any] | None = None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def samples(self) -> int:
        return int(self.X.shape[0])

    def mask(self, part: str) -> np.ndarray:
        """(N,) bool, the samples of ``part`` ("train", "val" or "test")."""
        if part not in PARTS:
            raise ValueError(f"unknown split {part!r}: one of {', '.join(PARTS)}")
        return self.split == PARTS.index(part)

    def part(self, part: str) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` of one split, in their units."""
        m = self.mask(part)
        return self.X[m], self.Y[m]

    def counts(self) -> dict[str, int]:
        """Samples per split."""
        return {p: int(np.count_nonzero(self.split == i)) for i, p in enumerate(PARTS)}

    @property
    def name(self) -> str:
        """``"<kind>-<stage>"``, the prefix of the models trained on it."""
        return f"{self.kind}-{self.stage}"

    def metadata(self) -> dict[str, Any]:
        """Everything but the arrays, as JSON-ready values."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "kind": str(self.kind),
            "stage": self.stage,
            "layout": str(self.layout),
            "feature_names": list(self.feature_names),
            "target_names": list(self.target_names),
            "counts": self.counts(),
            "sources": [s.to_json() for s in self.sources],
            "predictor": self.predictor,
            "info": self.info,
        }

    @property
    def sha256(self) -> str:
        """SHA-256 of the content (arrays and metadata): identifies the data models learned."""
        h = hashlib.sha256()
        for arr in (self.X, self.Y, self.split, self.source):
            h.update(np.ascontiguousarray(arr).tobytes())
        for arr in self.standardisation.arrays().values():
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(json.dumps(self.metadata(), sort_keys=True).encode())
        return h.hexdigest()


# ----------------------------------------------------------------------------- hashing


def episode_sha256(ep: Episode) -> str:
    """SHA-256 of an episode's content: its environment (YAML), controller and arrays."""
    h = hashlib.sha256()
    h.update(dump_env(ep.env).encode())
    h.update(ep.controller.encode())
    for arr in (ep.drone_pos, ep.drone_vel, ep.drone_acc, ep.people_pos, ep.people_vel):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(ep.contact, dtype=np.int8).tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------- common building


EpisodeLike = Episode | str | os.PathLike[str]


def _load(items: Iterable[EpisodeLike]) -> list[tuple[Episode, str, str]]:
    """``(episode, name, sha256)`` of each episode or episode file, in order."""
    out = []
    for item in items:
        if isinstance(item, Episode):
            name = item.env.meta.name or f"{item.env.env_type}-{item.env.meta.index}"
            out.append((item, name, episode_sha256(item)))
        else:
            path = Path(item)
            out.append((load_episode(path), str(path), file_sha256(path)))
    if not out:
        raise ValueError("no episodes given")
    return out


def _split_of(ep: Episode, name: str, types: tuple[str, ...]) -> tuple[str, int]:
    """The split (name, code) holding the episode's environment index."""
    env_type, index = ep.env.meta.type, ep.env.meta.index
    if env_type not in types:
        raise ValueError(f"{name}: environment type {env_type!r}, expected {' or '.join(types)}")
    if index is None:
        raise ValueError(f"{name}: environment has no meta.index, so it belongs to no split")
    for code, part in enumerate(PARTS):
        if index in split_indices(env_type, part):
            return part, code
    raise ValueError(f"{name}: index {index} of type {env_type} lies in no split (SPEC §3)")


def _assemble(
    kind: Kind,
    stage: str,
    layout: str,
    feature_names: tuple[str, ...],
    target_names: tuple[str, ...],
    loaded: list[tuple[Episode, str, str]],
    per_episode: Sequence[tuple[np.ndarray, np.ndarray]],
    predictor: dict[str, Any] | None,
    info: dict[str, Any],
) -> Dataset:
    """Stack per-episode samples, assign splits by trajectory, standardise from train."""
    types = get_stage(stage).train_types
    seen: dict[tuple[str, int], str] = {}
    sources, xs, ys, splits, src = [], [], [], [], []
    for k, ((ep, name, sha), (x, y)) in enumerate(zip(loaded, per_episode, strict=True)):
        part, code = _split_of(ep, name, types)
        key = (ep.env.meta.type, int(ep.env.meta.index))
        if key in seen:
            raise ValueError(f"{name}: the same environment ({key[0]} {key[1]}) as {seen[key]}")
        seen[key] = name
        sources.append(Source(name, sha, key[0], key[1], part, ep.frames, int(x.shape[0])))
        xs.append(x)
        ys.append(y)
        splits.append(np.full(x.shape[0], code, dtype=np.int8))
        src.append(np.full(x.shape[0], k, dtype=np.int32))
    X = np.concatenate(xs).astype(np.float64)
    Y = np.concatenate(ys).astype(np.float64)
    split = np.concatenate(splits)
    train = split == 0
    std = Standardisation.fit(X[train], Y[train], standardise_y=kind is not Kind.COLLISION)
    return Dataset(
        kind=kind,
        stage=stage,
        layout=layout,
        feature_names=feature_names,
        target_names=target_names,
        X=X,
        Y=Y,
        split=split,
        source=np.concatenate(src),
        standardisation=std,
        sources=tuple(sources),
        predictor=predictor,
        info=info,
    )


# ----------------------------------------------------------------------------- policy


def _describe_predictor(predictor: Any) -> dict[str, Any]:
    if isinstance(predictor, ConstantVelocityPredictor):
        return {"name": "constant-velocity", "horizon_s": predictor.horizon}
    describe = getattr(predictor, "describe", None)
    if callable(describe):
        return dict(describe())
    return {"name": type(predictor).__name__}


def _predicted_track(predictor: PathPredictor, ep: Episode) -> np.ndarray:
    """(T, 2) m, the predictor's output at every frame of a recording, as in closed loop."""
    track = getattr(predictor, "predict_track", None)
    if callable(track):
        return np.asarray(track(ep.companion_pos, ep.companion_vel), dtype=np.float64)
    # Generic protocol: one frame at a time, in order, B = 1.
    world = episode_world(ep)
    predictor.reset(take(world, [0]))
    out = np.empty((ep.frames, 2))
    for t in range(ep.frames):
        out[t] = np.asarray(predictor.predict(take(world, [t])), dtype=np.float64)[0]
    return out


def build_policy_dataset(
    stage: str,
    episodes: Iterable[EpisodeLike],
    predictor: PathPredictor | None = None,
    params: FeatureParams = FeatureParams(),
) -> Dataset:
    """The policy dataset of a stage (SPEC §5, §9): features -> commanded acceleration.

    Args:
        stage: ``"AB"``, ``"D"``, ``"KL"`` or ``"Lab"``.
        episodes: the expert's episodes (objects or ``.parquet`` files) of the stage's types.
        predictor: feeds ``f_g``: ``None`` (constant velocity, ``params.horizon`` ahead) or a
            :class:`~nasfm.perception.features.PathPredictor` (a trained one:
            :func:`nasfm.learn.modelset.load_path_predictor`).
        params: the force parameters.

    Returns:
        X (N, 13 | 15) in the stage's layout, Y (N, 3) m/s², frames ``0 .. T-2`` of each episode.

    Raises:
        ValueError: unknown stage, an episode of another type, without an index, outside
            the splits, or the same environment twice; :class:`~nasfm.episodes.store.StoreError`
            for an unreadable episode file.
    """
    layout = policy_stage(stage).layout
    if predictor is None:
        predictor = ConstantVelocityPredictor(params.horizon)
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        T = ep.frames - 1
        predicted = _predicted_track(predictor, ep)
        X = episode_features(ep, layout, predicted, params)
        samples.append((X[:T], np.asarray(ep.drone_acc[:T], dtype=np.float64)))
    return _assemble(
        Kind.POLICY,
        stage,
        layout,
        tuple(LAYOUTS[layout]),
        POLICY_TARGETS,
        loaded,
        samples,
        _describe_predictor(predictor),
        {"features": params.model_dump()},
    )


# ----------------------------------------------------------------------------- path predictor


def build_path_dataset(
    episodes: Iterable[EpisodeLike], window: int = 10, horizon_frames: int = 30
) -> Dataset:
    """The human path predictor's dataset (SPEC §6, thesis 5.1.1).

    For each trajectory and each axis (x, then y), frame ``t`` (``window <= t <= T - 1 -
    horizon_frames``) gives one sample: X = the ``window`` increments ending at ``t``, Y =
    ``pos[t + horizon_frames] - pos[t]``. Windows never cross two trajectories.

    Args:
        episodes: ``Paths`` episodes (objects or files).
        window: increments per input (10).
        horizon_frames: frames ahead of the target (30 = 1 s at 30 Hz).

    Returns:
        X (N, window) m, Y (N, 1) m; ``2 * (T - window - horizon_frames)`` samples per episode.
    """
    if window < 1 or horizon_frames < 1:
        raise ValueError(f"window ({window}) and horizon_frames ({horizon_frames}) must be >= 1")
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        n = ep.frames - window - horizon_frames  # samples per axis
        xs, ys = [], []
        for axis in range(2):
            pos = ep.companion_pos[:, axis]
            if n > 0:
                xs.append(increment_windows(pos, window)[:n])
                t = np.arange(window, window + n)
                ys.append((pos[t + horizon_frames] - pos[t])[:, None])
        X = np.concatenate(xs) if xs else np.zeros((0, window))
        Y = np.concatenate(ys) if ys else np.zeros((0, 1))
        samples.append((X, Y))
    return _assemble(
        Kind.PREDICTOR,
        "paths",
        PATH_LAYOUT,
        path_feature_names(window),
        (f"disp_{horizon_frames}",),
        loaded,
        samples,
        None,
        {"window": window, "horizon_frames": horizon_frames},
    )


# ----------------------------------------------------------------------------- collision


def build_collision_dataset(
    episodes: Iterable[EpisodeLike],
    label_frames: int = 30,
    params: FeatureParams = FeatureParams(),
) -> Dataset:
    """The collision detector's dataset (SPEC §7, thesis 5.2.1).

    Args:
        episodes: ``Collision`` episodes (objects or files), flown until the drone hits.
        label_frames: the last this many frames of a trajectory that ended in a collision
            (``Outcome.COLLISION``, the collision frame included) are labelled 1 (30 = 1 s).
        params: the force parameters of ``F_o``.

    Returns:
        X (N, 6) = ``[F_o(3), v_R(3)]`` for every frame, Y (N, 1) in {0, 1}.
    """
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        fo = obstacle_force(episode_world(ep), params)
        X = np.concatenate([fo, np.asarray(ep.drone_vel, dtype=np.float64)], axis=1)
        Y = np.zeros((ep.frames, 1))
        if ep.outcome == Outcome.COLLISION:
            Y[max(ep.frames - label_frames, 0) :] = 1.0
        samples.append((X, Y))
    return _assemble(
        Kind.COLLISION,
        "collision",
        COLLISION_LAYOUT,
        COLLISION_FEATURES,
        ("collision",),
        loaded,
        samples,
        None,
        {"label_frames": label_frames, "features": params.model_dump()},
    )


def build_dataset(
    stage: str,
    episodes: Iterable[EpisodeLike],
    predictor: PathPredictor | None = None,
) -> Dataset:
    """Any stage's dataset: a policy stage, ``"paths"`` or ``"collision"``."""
    kind = get_stage(stage).kind
    if kind is not Kind.POLICY and predictor is not None:
        raise ValueError(f"stage {stage!r} takes no path predictor")
    if kind is Kind.PREDICTOR:
        return build_path_dataset(episodes)
    if kind is Kind.COLLISION:
        return build_collision_dataset(episodes)
    return build_policy_dataset(stage, episodes, predictor)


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
    arrays = read_npz(
        path, MAX_DATASET_BYTES, MAX_DATASET_BYTES, "NASFM dataset file", DatasetError
    )
    if "metadata" not in arrays:
        raise DatasetError(f"{path}: not a NASFM dataset file (no metadata)")
    try:
        meta = json.loads(str(arrays["metadata"]))
    except json.JSONDecodeError:
        raise DatasetError(f"{path}: metadata is not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a NASFM dataset file (format is not {FORMAT!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: dataset version {meta.get('version')!r} is not supported "
            f"(this nasfm reads version {FORMAT_VERSION})"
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
