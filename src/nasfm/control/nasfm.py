"""The learned controller: path predictor -> features -> policy, with the collision override.

At every frame (SPEC §5-§7):

1. the human path predictor gives the companion's position 1 s ahead (the learned
   model, or constant velocity for the ablation);
2. the force features of the policy's layout are computed from the world;
3. the policy maps them to an acceleration;
4. the collision detector estimates P(collision within 1 s) from ``F_o`` and
   ``v_R``; where it exceeds 0.5 the policy's command is replaced by an avoidance
   action: brake the velocity component toward the obstacles and push along
   ``F_o`` (ours; the thesis names the mechanism, not its law).

The controller is built from objects: a policy, a path predictor and a collision detector
(:class:`nasfm.learn.modelset.ModelSet` loads them from a model folder and checks them against
each other; ``--controller nasfm:MODEL_DIR,...`` on the command line names one).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import FeatureParams, SimParams
from ..perception.collision import CollisionDetector
from ..perception.features import (
    feature_vector,
    obstacle_force,
)
from ..perception.predictor import ConstantVelocityPredictor, PathPredictor
from ..sim.state import WorldBatch

__all__ = ["NASFMController", "avoidance"]


def avoidance(f_o: np.ndarray, v: np.ndarray, tau: float = 0.3, push: float = 1.0) -> np.ndarray:
    """The collision override: brake toward the obstacles, push away along ``F_o``.

    Args:
        f_o: (B, 3) the static object repulsive force (points away from obstacles).
        v: (B, 3) m/s, the drone's velocity.
        tau: s, time to cancel the velocity component toward the obstacles.
        push: m/s², acceleration along ``F_o``.

    Returns:
        (B, 3) m/s².
    """
    n = np.linalg.norm(f_o, axis=1, keepdims=True)
    u = np.where(n > 1e-12, f_o / np.maximum(n, 1e-12), 0.0)
    toward = np.minimum(np.einsum("ij,ij->i", v, u), 0.0)[:, None]
    return (-toward / tau + push) * u


class NASFMController:
    """Learned policy + path predictor + collision detector (see the module docstring).

    Args:
        policy: features -> acceleration: ``predict((B, n)) -> (B, 3)`` m/s², with ``layout``
            (the feature layout it was trained on) and ``stem`` attributes.
        predictor: the companion's position 1 s ahead (default: constant velocity).
        detector: a :class:`~nasfm.perception.collision.CollisionDetector`, or None for no
            collision override.
        feature_params: the force parameters the policy was trained with.
        sim: the simulator's limits (the command is clipped to ``a_max``).
        name: the controller's name in episodes and tables.
    """

    def __init__(
        self,
        policy: Any,
        predictor: PathPredictor | None = None,
        detector: CollisionDetector | None = None,
        feature_params: FeatureParams | None = None,
        sim: SimParams | None = None,
        name: str | None = None,
    ) -> None:
        self.policy = policy
        self.predictor = predictor or ConstantVelocityPredictor()
        self.detector = detector
        self.features = feature_params or FeatureParams()
        self.sim = sim or SimParams()
        self.name = name or f"nasfm:{policy.stem}"
        self.overrides = 0  # frames where the collision detector took over

    def reset(self, world: WorldBatch) -> None:
        self.predictor.reset(world)
        self.overrides = 0

    def act(self, world: WorldBatch) -> np.ndarray:
        predicted = self.predictor.predict(world)
        # F_o once per frame: a feature and the collision detector's input alike
        f_o = None if self.detector is None else obstacle_force(world, self.features)
        x = feature_vector(world, predicted, self.policy.layout, self.features, f_o)
        accel = np.asarray(self.policy.predict(x), dtype=np.float64)
        if f_o is not None and self.detector is not None:
            p = self.detector.predict_proba(f_o, world.drone_vel)
            danger = np.asarray(p).reshape(-1) > self.detector.threshold
            if danger.any():
                accel = np.where(danger[:, None], avoidance(f_o, world.drone_vel), accel)
                self.overrides += int(danger.sum())
        return np.clip(accel, -self.sim.a_max, self.sim.a_max)
