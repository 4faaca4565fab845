"""The collision detector (SPEC §7, thesis 5.2): P(collision within 1 s) from ``F_o`` and ``v_R``.

A trained ``collision`` model maps ``[F_o(3), v_R(3)]`` (the full 3-D object repulsive force of
SPEC §5 and the drone's velocity, m/s) to the probability that the drone hits an obstacle
within the next second. At run time the controller overrides the policy when it exceeds the
model's threshold (0.5).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..config import FeatureParams
from ..learn.datasets import Kind
from ..learn.models import Model, load_model
from ..sim.state import WorldBatch
from .features import obstacle_force

__all__ = ["CollisionDetector", "load_collision_detector"]


class CollisionDetector:
    """A trained collision model, with the inputs spelled out.

    Args:
        model: a ``collision`` :class:`~nasfm.learn.models.Model`.
    """

    def __init__(self, model: Model) -> None:
        if model.kind != Kind.COLLISION:
            where = model.path or model.stem
            raise ValueError(f"{where}: a {model.kind} model, not a collision detector")
        self.model = model

    @property
    def metadata(self) -> dict[str, Any]:
        return self.model.metadata

    @property
    def threshold(self) -> float:
        return self.model.threshold

    def predict_proba(self, f_o: np.ndarray, v_r: np.ndarray) -> np.ndarray:
        """(N, 3) object repulsive force and (N, 3) m/s drone velocity -> (N,) probability."""
        f_o = np.asarray(f_o, dtype=np.float64).reshape(-1, 3)
        v_r = np.asarray(v_r, dtype=np.float64).reshape(-1, 3)
        if f_o.shape != v_r.shape:
            raise ValueError(f"f_o {f_o.shape} and v_r {v_r.shape} must have the same shape")
        return self.model.predict_proba(np.concatenate([f_o, v_r], axis=1))

    def predict(self, f_o: np.ndarray, v_r: np.ndarray) -> np.ndarray:
        """(N,) bool: a collision is imminent (probability above the threshold)."""
        return self.predict_proba(f_o, v_r) > self.threshold

    def proba_world(self, world: WorldBatch, params: FeatureParams | None = None) -> np.ndarray:
        """(B,) probability for every environment of a batch (``F_o`` computed here).

        ``params`` must be the force parameters the detector was trained with (default).
        """
        fo = obstacle_force(world, params or FeatureParams())
        return self.predict_proba(fo, world.drone_vel)


def load_collision_detector(path: str | os.PathLike[str]) -> CollisionDetector:
    """Read a trained collision detector (``collision-collision-<model>.npz``)."""
    return CollisionDetector(load_model(path, kind="collision"))
