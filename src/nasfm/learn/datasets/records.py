"""The in-memory dataset, its sources (episodes) and its standardisation; names and formats."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np

from ...loaders import InputError
from ...sim.episode import Episode
from ...stages import STAGES
from ...world.spec import dump_env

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
