"""The models the benchmark times: from a folder of saved models, or untrained ones built here."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..learn.datasets import (
    COLLISION_FEATURES,
    COLLISION_LAYOUT,
    PATH_LAYOUT,
    POLICY_TARGETS,
    Dataset,
    Kind,
    Standardisation,
    path_feature_names,
)
from ..learn.fastmlp import FastModel
from ..learn.models import MODELS, Model, load_model, make_model, model_filename
from ..perception.features import LAYOUTS
from ..stages import STAGES

__all__ = ["MODEL_PREFERENCE", "STAGE_PREFERENCE", "ControllerModels", "controller_models",
           "synthetic_models"]  # fmt: skip

#: Policy stages in order of preference when a folder holds several (KL: 15 inputs, obstacles).
STAGE_PREFERENCE = ("KL", "Lab", "AB", "D")
#: Models of each kind in order of preference: the policy with the most parameters a run
#: flies (the wide DAgger one, beyond the thesis), then the thesis's run-time choices.
MODEL_PREFERENCE = {
    Kind.POLICY: ("mlp3-wide-dagger", "mlp5", "mlp3", "linear", "naive"),
    Kind.PREDICTOR: ("mlp5", "mlp3", "linear", "naive"),
    Kind.COLLISION: ("mlp2", "mlp3", "logistic", "naive"),
}


@dataclasses.dataclass(frozen=True)
class ControllerModels:
    """The three models of the learned controller (predictor and detector may be absent)."""

    policy: Model
    predictor: Model | None
    collision: Model | None
    source: str  # the folder, or "untrained (in-process)"
    #: the file each model came from (policy, predictor, detector; its stem names a DAgger
    #: policy, which the model itself names by its network); None: named by the model
    files: tuple[str | None, str | None, str | None] = (None, None, None)

    def describe(self) -> dict[str, Any]:
        def stem(m: Model | None, file: str | None) -> str | None:
            return None if m is None else (Path(file).stem if file else m.stem)

        params = {
            k: (None if m is None else m.parameter_count())
            for k, m in (("policy", self.policy), ("predictor", self.predictor),
                         ("collision", self.collision))
        }  # fmt: skip
        return {
            "source": self.source,
            "policy": stem(self.policy, self.files[0]),
            "predictor": stem(self.predictor, self.files[1]),
            "collision": stem(self.collision, self.files[2]),
            "parameters": params,
        }


def _synthetic_dataset(kind: Kind, stage: str, rng: np.random.Generator) -> Dataset:
    """A tiny random dataset (train split only) with the layout of ``kind`` / ``stage``."""
    if kind is Kind.POLICY:
        layout = STAGES[stage].layout
        features, targets = tuple(LAYOUTS[layout]), POLICY_TARGETS
    elif kind is Kind.PREDICTOR:
        layout, features, targets = PATH_LAYOUT, path_feature_names(10), ("disp_30",)
    else:
        layout, features, targets = COLLISION_LAYOUT, COLLISION_FEATURES, ("collision",)
    n = 64
    X = rng.normal(size=(n, len(features)))
    Y = rng.normal(size=(n, len(targets)))
    if kind is Kind.COLLISION:
        Y = (Y > 0).astype(np.float64)
    return Dataset(
        kind=kind,
        stage=stage,
        layout=layout,
        feature_names=features,
        target_names=targets,
        X=X,
        Y=Y,
        split=np.zeros(n, dtype=np.int8),
        source=np.zeros(n, dtype=np.int32),
        standardisation=Standardisation.fit(X, Y, standardise_y=kind is not Kind.COLLISION),
        sources=(),
        info={"synthetic": True},
    )


def synthetic_models(stage: str = "KL", seed: int = 0) -> ControllerModels:
    """Untrained models of the run-time architectures: policy mlp5, predictor mlp5, mlp2."""
    rng = np.random.default_rng(seed)
    return ControllerModels(
        policy=make_model(Kind.POLICY, "mlp5", _synthetic_dataset(Kind.POLICY, stage, rng), seed),
        predictor=make_model(
            Kind.PREDICTOR, "mlp5", _synthetic_dataset(Kind.PREDICTOR, "paths", rng), seed
        ),
        collision=make_model(
            Kind.COLLISION, "mlp2", _synthetic_dataset(Kind.COLLISION, "collision", rng), seed
        ),
        source="untrained (in-process)",
    )


def _pick(folder: Path, kind: Kind, stages: tuple[str, ...]) -> tuple[Model | None, str | None]:
    for stage in stages:
        for name in MODEL_PREFERENCE[kind]:
            path = folder / model_filename(kind, stage, name)
            if path.is_file():
                return load_model(path), str(path)
    return None, None


def controller_models(models_dir: str | os.PathLike[str] | None = None) -> ControllerModels:
    """The models to time: from a folder of saved models, or untrained ones.

    From a folder: the policy of the first stage of :data:`STAGE_PREFERENCE` that has one
    (mlp3-wide-dagger, else mlp5, mlp3, linear, naive), the path predictor (mlp5 first) and
    the collision detector (mlp2 first); a missing predictor or detector is left out of the
    step.

    Raises:
        FileNotFoundError: no such folder. ValueError: no policy model in it.
    """
    if models_dir is None:
        return synthetic_models()
    folder = Path(models_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such model folder")
    policy, policy_file = _pick(folder, Kind.POLICY, STAGE_PREFERENCE)
    if policy is None:
        names = ", ".join(MODELS[Kind.POLICY])
        raise ValueError(f"{folder}: no policy model (policy-<stage>-<{names}>.npz)")
    predictor, predictor_file = _pick(folder, Kind.PREDICTOR, ("paths",))
    collision, collision_file = _pick(folder, Kind.COLLISION, ("collision",))
    return ControllerModels(
        policy, predictor, collision, str(folder), (policy_file, predictor_file, collision_file)
    )


def _fast(models: ControllerModels) -> ControllerModels:
    def wrap(m: Model | None) -> Any:
        return None if m is None else FastModel(m)

    return ControllerModels(
        wrap(models.policy), wrap(models.predictor), wrap(models.collision), models.source,
        models.files,
    )  # fmt: skip
