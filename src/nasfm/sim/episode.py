"""One recorded episode: the states of one environment, frame by frame."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import FeatureParams, SimParams
from ..world.metric import proxemic_score
from ..world.spec import EnvSpec
from .state import Outcome

__all__ = ["Episode"]

_FEATURES = FeatureParams()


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
