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

``--controller nasfm:MODEL_DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off]``
``[,safety=on]`` builds it from a folder of saved models (names ``<kind>-<stage>-<model>``);
``safety=on`` adds the braking filter of :mod:`nasfm.control.safety` under it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import FeatureParams, SimParams
from ..perception.features import (
    ConstantVelocityPredictor,
    PathPredictor,
    feature_vector,
    obstacle_force,
)
from ..sim.state import WorldBatch

__all__ = ["NASFMController", "avoidance", "from_argument"]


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
    """Learned policy + path predictor + collision detector (see the module docstring)."""

    def __init__(
        self,
        policy,
        predictor: PathPredictor | None = None,
        detector=None,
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
        x = feature_vector(world, predicted, self.policy.layout, self.features)
        accel = np.asarray(self.policy.predict(x), dtype=np.float64)
        if self.detector is not None:
            f_o = obstacle_force(world, self.features)
            p = self.detector.predict_proba(np.concatenate([f_o, world.drone_vel], axis=1))
            danger = np.asarray(p).reshape(-1) > 0.5
            if danger.any():
                accel = np.where(danger[:, None], avoidance(f_o, world.drone_vel), accel)
                self.overrides += int(danger.sum())
        return np.clip(accel, -self.sim.a_max, self.sim.a_max)


#: The model of each kind used when a folder holds several and none is named: the thesis's
#: choices (the 5-layer predictor had the lowest MSE, the 2-layer detector the best accuracy).
PREFERRED = {"predictor": "mlp5", "collision": "mlp2", "policy": "mlp5"}


def _find(folder: Path, kind: str, name: str | None) -> Path | None:
    """The model file of ``kind`` in ``folder``: the one named, else the only or preferred one."""
    if name is not None:
        candidates = [p for p in folder.iterdir() if p.name == name or p.stem == name]
        if not candidates:
            raise ValueError(f"{folder}: no model named {name!r}")
        return candidates[0]
    found = sorted(p for p in folder.iterdir() if p.name.startswith(f"{kind}-"))
    if not found:
        return None
    stems = sorted({p.name.split(".")[0] for p in found})
    preferred = [p for p in found if p.name.split(".")[0].endswith(f"-{PREFERRED[kind]}")]
    if len(stems) > 1 and len(preferred) == 1:
        return preferred[0]
    if len(stems) > 1:
        raise ValueError(
            f"{folder}: several {kind} models ({', '.join(stems)}): name one with {kind}=NAME"
        )
    return found[0]


def from_argument(arg: str | None) -> NASFMController:
    """Build the controller from ``DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off]``."""
    from ..learn.fastmlp import FastModel
    from ..learn.models import load_model as load_torch_model
    from ..perception.predictor import LearnedPathPredictor, PathModel

    def load_model(path: Path):  # numpy inference: 4x faster per frame than torch
        return FastModel(load_torch_model(path))

    if not arg:
        raise ValueError("nasfm: give the model folder, e.g. --controller nasfm:runs/models")
    folder_text, *options = arg.split(",")
    folder = Path(folder_text)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such model folder")
    opts: dict[str, str] = {}
    for opt in options:
        key, sep, value = opt.partition("=")
        if not sep or key not in ("policy", "predictor", "collision", "safety"):
            raise ValueError(
                f"nasfm:{arg}: option {opt!r} is not policy=, predictor=, collision= or safety="
            )
        opts[key] = value
    policy_path = _find(folder, "policy", opts.get("policy"))
    if policy_path is None:
        raise ValueError(f"{folder}: no policy model (policy-<stage>-<model>)")
    policy = load_model(policy_path)
    predictor = None
    if opts.get("predictor") != "cv":
        path = _find(folder, "predictor", opts.get("predictor"))
        if path is not None:
            predictor = LearnedPathPredictor(PathModel(load_model(path)))
    detector = None
    if opts.get("collision") != "off":
        path = _find(folder, "collision", opts.get("collision"))
        if path is not None:
            detector = load_model(path)
    suffix = "".join(f",{k}={v}" for k, v in opts.items() if k != "policy")
    # the file's name, not the model's own stem: a DAgger policy is an "mlp3" network kept
    # as policy-<stage>-mlp3-dagger, and its runs must say so
    stem = policy_path.name.split(".")[0]
    ctrl = NASFMController(policy, predictor, detector, name=f"nasfm:{stem}{suffix}")
    if opts.get("safety", "off") not in ("on", "off"):
        raise ValueError(f"nasfm:{arg}: safety= takes on or off")
    if opts.get("safety") == "on":
        from .safety import SafetyFilter

        return SafetyFilter(ctrl)
    return ctrl
