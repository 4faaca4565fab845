"""One recorded episode: the states of one environment, frame by frame."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import FeatureParams, SimParams
from ..world.metric import proxemic_score
from ..world.spec import EnvSpec
from .state import Outcome

__all__ = ["Episode", "Ragged", "SensedLayer"]

_FEATURES = FeatureParams()


@dataclasses.dataclass(frozen=True)
class Ragged:
    """Rows of points of varying length: row ``f`` is ``values[offsets[f] : offsets[f + 1]]``.

    Attributes:
        values: (N, D) float32, every row's points one after another.
        offsets: (F + 1,) int64, 0 first, non-decreasing, N last.
    """

    values: np.ndarray
    offsets: np.ndarray

    @classmethod
    def of(cls, rows, dim: int) -> Ragged:
        """The rows ``rows`` (each (n, dim), any float type) stored as float32."""
        lengths = [len(r) for r in rows]
        offsets = np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64)
        parts = [np.asarray(r, dtype=np.float32).reshape(-1, dim) for r in rows]
        values = np.concatenate(parts) if parts else np.empty((0, dim), np.float32)
        return cls(values.reshape(-1, dim), offsets)

    @property
    def rows(self) -> int:
        return self.offsets.shape[0] - 1

    @property
    def lengths(self) -> np.ndarray:
        """(F,) int64: the points in each row."""
        return np.diff(self.offsets)

    def row(self, f: int) -> np.ndarray:
        """(n, D) float32: row ``f``'s points."""
        return self.values[self.offsets[f] : self.offsets[f + 1]]

    def equals(self, other: Ragged) -> bool:
        """The same rows, bit for bit."""
        return np.array_equal(self.offsets, other.offsets) and np.array_equal(
            self.values, other.values
        )


@dataclasses.dataclass(frozen=True)
class SensedLayer:
    """What the drone sensed on board in each frame (flown under ``--sensing ...+seen``).

    Every point is in the **odometry frame**: the world's axes, placed from the drone's own
    estimate of its position (the world frame where the drone's state is exact; under on-board
    odometry it drifts with the estimate, as the controller saw it). ``T`` rows, one per frame.

    Attributes:
        scanned: (T,) bool, the frames that hold a range scan (a fresh scan at most every
            ``SCAN_RECORD_S`` s, :mod:`nasfm.sim.sensed_record`, to keep the file small).
        hits: (T rows, 3) float32 m, the scan's returns (rays with no return or lost left
            out) placed at the estimated position the scan was taken from; empty where not
            ``scanned``.
        detections: (T rows, 2) float32 m, the camera's latest detections on the ground
            (false positives included).
        tracks: (T rows, 2) float32 m, the confirmed tracks the controller was shown (the
            companion, by its tag fix, is not among them).
    """

    scanned: np.ndarray
    hits: Ragged
    detections: Ragged
    tracks: Ragged

    def equals(self, other: SensedLayer) -> bool:
        """The same layer, bit for bit."""
        return (
            np.array_equal(self.scanned, other.scanned)
            and self.hits.equals(other.hits)
            and self.detections.equals(other.detections)
            and self.tracks.equals(other.tracks)
        )


@dataclasses.dataclass(frozen=True)
class Episode:
    """The recorded states of one environment.

    Frame ``t`` holds the state at time ``t * dt`` and the acceleration the
    controller commanded in that state (applied from frame ``t`` to ``t + 1``;
    zero in the last frame, where the episode ended). ``T`` frames, ``P`` people
    (0 = companion, 1.. = bots).
    """

    env: EnvSpec
    controller: str
    outcome: Outcome
    drone_pos: np.ndarray  # (T, 3) m
    drone_vel: np.ndarray  # (T, 3) m/s
    drone_acc: np.ndarray  # (T, 3) m/s², commanded (after the drone's limits)
    people_pos: np.ndarray  # (T, P, 2) m
    people_vel: np.ndarray  # (T, P, 2) m/s
    contact: np.ndarray  # (T,) int8 Contact bits: what the drone touched on arriving in frame t
    seed: int | None = None  # seed of the controller's randomness, if any
    dt: float = SimParams().dt  # s, the time between frames
    # (T,) m/s², how far a safety filter raised the command of frame t along the surface's
    # normal (0: the controller's own command went through); None: flown without one
    braking: np.ndarray | None = None
    # what the drone sensed on board (flown under ``+seen``); None: flown on the map and truth
    sensed: SensedLayer | None = None

    @property
    def frames(self) -> int:
        return self.drone_pos.shape[0]

    @property
    def time(self) -> np.ndarray:
        """(T,) s."""
        return np.arange(self.frames) * self.dt

    @property
    def companion_pos(self) -> np.ndarray:
        """(T, 2) m, on the ground."""
        return self.people_pos[:, 0]

    @property
    def companion_vel(self) -> np.ndarray:
        """(T, 2) m/s."""
        return self.people_vel[:, 0]

    @property
    def companion_centre(self) -> np.ndarray:
        """(T, 3) m, the companion's centre point (ground + ``FeatureParams.centre_height``)."""
        xy = self.companion_pos
        return np.concatenate([xy, np.full((xy.shape[0], 1), _FEATURES.centre_height)], axis=1)

    @property
    def metric(self) -> np.ndarray:
        """(T,) the proxemic score of every frame (SPEC §8)."""
        return proxemic_score(self.companion_centre, self.drone_pos)

    @property
    def contacts(self) -> int:
        """Contact onsets: frames where the drone touches something it did not touch before."""
        c = self.contact != 0
        return int(np.count_nonzero(c[1:] & ~c[:-1]) + (1 if c.size and c[0] else 0))
