"""A trained model: its metadata, standardisation and weights; building and layout checks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..datasets import Dataset, Kind, Standardisation
from .architectures import (
    ARCHITECTURES,
    FORMAT,
    FORMAT_VERSION,
    MLP,
    MODELS,
    LayoutMismatchError,
    ModelName,
)

# ----------------------------------------------------------------------------- the model


class Model:
    """A trained (or untrained) model with its standardisation and metadata.

    Attributes:
        metadata: JSON-ready dict: ``kind``, ``stage``, ``model``, ``layout``,
            ``feature_names``, ``target_names``, ``architecture``, ``parameters``,
            ``training``, ``dataset``, ``metrics`` (filled by training).
        standardisation: of the training data.
        path: the file it was loaded from (or last saved to), or None.
    """

    def __init__(
        self,
        metadata: dict[str, Any],
        standardisation: Standardisation,
        weights: dict[str, np.ndarray] | None = None,
        module: MLP | None = None,
    ) -> None:
        self.metadata = metadata
        self.standardisation = standardisation
        self.weights = weights or {}  # linear / logistic: "coef" (O, F), "intercept" (O,)
        self.module = module
        self.path: Path | None = None

    # --- identity
    @property
    def kind(self) -> str:
        return self.metadata["kind"]

    @property
    def stage(self) -> str:
        return self.metadata["stage"]

    @property
    def name(self) -> str:
        return self.metadata["model"]

    @property
    def layout(self) -> str:
        return self.metadata["layout"]

    @property
    def feature_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["feature_names"])

    @property
    def target_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["target_names"])

    @property
    def is_classifier(self) -> bool:
        return self.kind == Kind.COLLISION

    @property
    def stem(self) -> str:
        """``<kind>-<stage>-<model>``."""
        return f"{self.kind}-{self.stage}-{self.name}"

    def __repr__(self) -> str:
        return f"Model({self.stem}, {self.parameter_count()} parameters)"

    # --- size
    def parameter_count(self) -> int:
        """Trainable parameters: all of them (the linear model: ``O * (F + 1)``)."""
        if self.module is not None:
            return sum(p.numel() for p in self.module.parameters() if p.requires_grad)
        return int(sum(np.asarray(w).size for w in self.weights.values()))

    # --- inference
    def _check_width(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        F = len(self.feature_names)
        if X.ndim != 2 or X.shape[1] != F:
            where = self.path or self.stem
            raise LayoutMismatchError(
                f"{where}: expects layout {self.layout!r} ({F} features), "
                f"given data of shape {tuple(X.shape)}"
            )
        return X

    def _forward(self, Xs: np.ndarray) -> np.ndarray:
        """(N, F) standardised inputs -> (N, O) standardised outputs (logits for classifiers)."""
        O = len(self.target_names)
        if self.name == ModelName.NAIVE:
            raise AssertionError("naive models predict in raw units")  # pragma: no cover
        if self.module is not None:
            self.module.eval()
            with torch.no_grad():
                out = self.module(torch.from_numpy(Xs.astype(np.float32)))
            return out.numpy().astype(np.float64).reshape(-1, O)
        coef, intercept = self.weights["coef"], self.weights["intercept"]
        return Xs @ coef.T + intercept

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Regressors: (N, O) outputs in the targets' units; classifiers: (N,) logits."""
        X = self._check_width(X)
        if self.name == ModelName.NAIVE:
            if self.is_classifier:
                return np.full(X.shape[0], -np.inf)
            return np.zeros((X.shape[0], len(self.target_names)))
        out = self._forward(self.standardisation.x(X))
        if self.is_classifier:
            return out[:, 0]
        return self.standardisation.y_inverse(out)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Raw inputs (N, F) -> raw outputs (N, O); a classifier returns (N,) int labels."""
        if self.is_classifier:
            return (self.predict_proba(X) > self.threshold).astype(np.int64)
        return self.decision(X)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Classifiers: (N,) probability of class 1 (a collision within 1 s)."""
        if not self.is_classifier:
            raise TypeError(f"{self.stem} is a regressor: use predict()")
        z = self.decision(X)
        with np.errstate(over="ignore"):
            return 1.0 / (1.0 + np.exp(-z))

    @property
    def threshold(self) -> float:
        """Class 1 when the probability exceeds this (SPEC §7: 0.5)."""
        return float(self.metadata.get("threshold", 0.5))


def make_model(kind: str, name: str, dataset: Dataset, seed: int = 0) -> Model:
    """An untrained model of ``kind`` for ``dataset`` (its layout and standardisation).

    MLP weights are initialised by ``torch.manual_seed(seed)`` (PyTorch's default init).
    """
    kind = Kind(kind)
    if dataset.kind != kind:
        raise ValueError(f"dataset {dataset.name} is a {dataset.kind} dataset, not {kind}")
    if name not in MODELS[kind]:
        raise ValueError(f"unknown {kind} model {name!r}: one of {', '.join(MODELS[kind])}")
    F, O = len(dataset.feature_names), len(dataset.target_names)
    meta: dict[str, Any] = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "kind": str(kind),
        "stage": dataset.stage,
        "model": str(name),
        "layout": str(dataset.layout),
        "feature_names": list(dataset.feature_names),
        "target_names": list(dataset.target_names),
        "dataset": {"sha256": dataset.sha256, "counts": dataset.counts(), **dataset.info},
    }
    if kind is Kind.COLLISION:
        meta["threshold"] = 0.5
    if kind is Kind.POLICY:
        meta["predictor"] = dataset.predictor
    module = None
    weights: dict[str, np.ndarray] = {}
    if name == ModelName.NAIVE:
        meta["architecture"] = {"type": "naive"}
    elif name in (ModelName.LINEAR, ModelName.LOGISTIC):
        meta["architecture"] = {"type": str(name)}
        weights = {"coef": np.zeros((O, F)), "intercept": np.zeros(O)}
    else:
        arch = ARCHITECTURES[(kind, name)]
        meta["architecture"] = {"type": "mlp", **arch.to_json()}
        torch.manual_seed(seed)
        module = MLP(F, O, arch)
    model = Model(meta, dataset.standardisation, weights, module)
    model.metadata["parameters"] = model.parameter_count()
    return model


# ----------------------------------------------------------------------------- layout check


def check_layout(
    model: Model, data: Dataset | tuple[str, ...] | list[str], source: str | None = None
) -> None:
    """Refuse data whose feature columns differ from the model's.

    Args:
        model: the model.
        data: a dataset, or the feature names of the data.
        source: how to name the data in the message (default: the dataset's name).

    Raises:
        LayoutMismatchError: ``"<model file>: expects layout 'full' (15 features), given
            layout 'vertical' (13 features) of <source>"``.
    """
    if isinstance(data, Dataset):
        names, layout, source = data.feature_names, data.layout, source or data.name
    else:
        names, layout = tuple(data), None
    if tuple(names) == model.feature_names:
        return
    given = f"layout {layout!r}" if layout else "features"
    where = model.path or model.stem
    raise LayoutMismatchError(
        f"{where}: expects layout {model.layout!r} ({len(model.feature_names)} features), "
        f"given {given} ({len(names)} features)" + (f" of {source}" if source else "")
    )
