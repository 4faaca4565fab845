"""Model sets: a folder of trained models, checked against each other, and the learned controller.

A model folder holds files named ``<kind>-<stage>-<model>`` (:func:`~nasfm.learn.models.
model_filename`): policies (``policy-KL-mlp3``), the path predictor (``predictor-paths-mlp5``)
and the collision detector (``collision-collision-mlp2``). A :class:`ModelSet` loads one policy
with its predictor and detector, checks each file's kind, stage and input layout against the
place it is used in, and builds the learned controller (:class:`~nasfm.control.nasfm.
NASFMController`) from the objects. Inference runs in numpy (:class:`~nasfm.learn.fastmlp.
FastModel`, 4x faster per frame than torch).

:class:`~nasfm.learn.learned.LearnedSpec` names such a controller as plain data, without
loading anything.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..control.nasfm import NASFMController
from ..control.safety import SafetyFilter
from ..perception.collision import CollisionDetector
from ..perception.predictor import LearnedPathPredictor, PathModel
from ..sim.rollout import Controller
from ..stages import STAGES, ModelKind, find_model_file, policy_stage
from .fastmlp import FastModel
from .models import load_model
from .options import CONSTANT_VELOCITY, OFF, ModelSetError

__all__ = [
    "ModelSet",
    "ModelSetError",
    "find_model",
    "load_collision_detector",
    "load_path_predictor",
]


def find_model(
    folder: Path, kind: str, name: str | None = None, stage: str | None = None
) -> Path | None:
    """The ``.npz`` model file of ``kind`` in ``folder``
    (:func:`~nasfm.stages.find_model_file`; ``stage``: the hint among several).

    Raises:
        ModelSetError: the named file is missing (listing those of the kind), or several
            models of the kind fit and none is preferred.
    """
    try:
        return find_model_file(folder, kind, ".npz", name, stage)
    except ValueError as exc:
        raise ModelSetError(str(exc)) from None


def _load(path: Path, kind: ModelKind, layout: str, numpy: bool = True) -> Any:
    """A model file (as a numpy model if ``numpy``), refused unless its kind and layout fit."""
    model = load_model(path, kind=kind, layout=layout)  # ModelMismatchError names the misfit
    return FastModel(model) if numpy else model


def load_path_predictor(path: str | os.PathLike[str], numpy: bool = True) -> LearnedPathPredictor:
    """A trained path predictor (``predictor-paths-<model>``) ready for the controller.

    Args:
        path: the model file.
        numpy: run it in numpy (:class:`~nasfm.learn.fastmlp.FastModel`, fast per frame);
            False: in torch (the datasets are built with it; equal to 1e-12, not bit for bit).
    """
    layout = STAGES["paths"].layout
    model = _load(Path(path), ModelKind.PREDICTOR, layout, numpy)
    return LearnedPathPredictor(PathModel(model))


def load_collision_detector(path: str | os.PathLike[str]) -> CollisionDetector:
    """A trained collision detector (``collision-collision-<model>``)."""
    layout = STAGES["collision"].layout
    return CollisionDetector(_load(Path(path), ModelKind.COLLISION, layout))


@dataclass(frozen=True)
class ModelSet:
    """One policy with the predictor and collision detector it flies with.

    Attributes:
        folder: where the models come from.
        policy: the policy (numpy inference); ``policy.stage`` is its training stage.
        predictor: the learned path predictor, or None for constant velocity.
        detector: the collision detector, or None for no collision override.
    """

    folder: Path
    policy: FastModel
    predictor: LearnedPathPredictor | None
    detector: CollisionDetector | None

    @classmethod
    def load(
        cls,
        folder: str | os.PathLike[str],
        policy: str | None = None,
        predictor: str | None = None,
        collision: str | None = None,
        stage: str | None = None,
    ) -> ModelSet:
        """Load a model set from a folder.

        Args:
            folder: the model folder.
            policy: the policy's file name or stem (default: the only or preferred one).
            predictor: the predictor's name, ``"cv"`` for constant velocity (default: the
                folder's predictor if it has one, else constant velocity).
            collision: the detector's name, ``"off"`` for none (default: the folder's).
            stage: if given, the policy must have been trained on this stage.

        Raises:
            ModelSetError: a missing folder or file, or a file of the wrong kind, stage or
                layout for its place.
        """
        root = Path(folder)
        if not root.is_dir():
            raise ModelSetError(f"{root}: no such model folder")
        path = find_model(root, ModelKind.POLICY, policy, stage)
        if path is None:
            raise ModelSetError(f"{root}: no policy model (policy-<stage>-<model>)")
        head = load_model(path, kind=ModelKind.POLICY, stage=stage)
        trained = policy_stage(head.stage)
        pol = _load(path, ModelKind.POLICY, trained.layout)
        pred = None
        if predictor != CONSTANT_VELOCITY:
            p = find_model(root, ModelKind.PREDICTOR, predictor)
            pred = load_path_predictor(p) if p is not None else None
        det = None
        if collision != OFF:
            p = find_model(root, ModelKind.COLLISION, collision)
            det = load_collision_detector(p) if p is not None else None
        return cls(root, pol, pred, det)

    def controller(self, safety: bool = False, name: str | None = None) -> Controller:
        """The learned controller of this set (over the braking safety filter if ``safety``)."""
        ctrl = NASFMController(
            self.policy, self.predictor, self.detector, name=name or self.policy.stem
        )
        if not safety:
            return ctrl
        guarded = SafetyFilter(ctrl)
        if name is not None:
            guarded.name = name  # the row's own name already says "+ safety filter"
        return guarded
