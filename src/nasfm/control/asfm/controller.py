"""The ASFM controller: the sum of the social forces, read as an acceleration."""

from __future__ import annotations

import numpy as np

from ...perception.online import OnlinePathPredictor
from ...sim.state import WorldBatch
from .params import ASFMParams
from .targets import asfm_force, choose_targets, detour

# ----------------------------------------------------------------------------- controller


class ASFMController:
    """The ASFM baseline controller (SPEC §11): see the module notes.

    Not privileged: it sees the people's positions and velocities, the obstacles and the
    drone's state, never the companion's goals.
    """

    name = "asfm"

    def __init__(self, params: ASFMParams | None = None) -> None:
        self.params = params or ASFMParams()
        self.predictor = OnlinePathPredictor(self.params.predictor)
        self._heading: np.ndarray | None = None
        self._choice: np.ndarray | None = None

    @property
    def n_heights(self) -> int:
        return 1 + len(self.params.alt_heights)

    def reset(self, world: WorldBatch) -> None:
        """Start a batch: the drone's present bearing from the companion counts as beside."""
        self.predictor.reset(world)
        rel = world.drone_pos[:, :2] - world.companion_pos
        n = np.linalg.norm(rel, axis=1)
        u = np.where(n[:, None] > 1e-6, rel / np.maximum(n, 1e-12)[:, None], [[0.0, 1.0]])
        self._heading = np.stack([u[:, 1], -u[:, 0]], axis=1)  # the drone on the left
        self._choice = np.zeros(world.batch_size, dtype=np.int64)  # left, cruise height

    def act(self, world: WorldBatch) -> np.ndarray:
        """(B, 3) m/s², the commanded acceleration."""
        p = self.params
        H = self.n_heights
        if self._heading is None or self._heading.shape[0] != world.batch_size:
            self.reset(world)
        vel = world.companion_vel
        speed = np.linalg.norm(vel, axis=1)
        walking = speed > max(p.heading_min_speed, 1e-9)
        self._heading = np.where(
            walking[:, None], vel / np.maximum(speed, 1e-12)[:, None], self._heading
        )
        # the drone went round to the other side: that side at cruise height becomes nominal
        rel = world.drone_pos[:, :2] - world.companion_pos
        lateral = self._heading[:, 0] * rel[:, 1] - self._heading[:, 1] * rel[:, 0]
        side = np.where(self._choice // H == 0, 1.0, -1.0)
        flip = side * lateral < -p.side_hysteresis
        self._choice = np.where(flip, np.where(side > 0, H, 0), self._choice)
        predicted = self.predictor.predict(world)
        self._choice, t_now, t_ahead = choose_targets(
            world, predicted, self._heading, self._choice, p
        )
        t_now, t_ahead = detour(world, t_now, p), detour(world, t_ahead, p)
        return asfm_force(world, t_now, t_ahead, p)
