"""Run the exported models without torch or scikit-learn: onnxruntime and numpy only.

:class:`OnnxModel` has the inference interface of :class:`~nasfm.learn.models.Model` and
:class:`~nasfm.learn.fastmlp.FastModel` (``predict``, ``predict_proba``, ``decision``, and
``kind``, ``stage``, ``name``, ``layout``, ``feature_names``, ``metadata``, ``stem``,
``threshold``), so the controller core (:mod:`nasfm.deploy.core`) runs from ``.onnx`` files
alone. :func:`load_models` picks the policy, path predictor and collision detector of a folder
(``.onnx`` files; ``.npz`` model files through the training stack when asked for).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from ..stages import find_model_file

__all__ = ["ModelFiles", "OnnxModel", "load_models"]


class OnnxModel:
    """One exported model (``<kind>-<stage>-<model>.onnx``) run by onnxruntime on the CPU.

    Args:
        path: the ``.onnx`` file written by :func:`nasfm.deploy.onnx.export_model`.
        threads: intra-op threads of the session (1: the B = 1 call is all overhead anyway).

    Raises:
        ValueError: not a readable NASFM ONNX file (``"<path>: <what>"``).
    """

    def __init__(self, path: str | os.PathLike[str], threads: int = 1) -> None:
        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(
                str(self.path), opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own types for missing / bad files
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"{self.path}: cannot be read as an ONNX model ({first})") from None
        props = self.session.get_modelmeta().custom_metadata_map
        if props.get("nasfm.format") != "nasfm.onnx":
            raise ValueError(f"{self.path}: nasfm.format: not a NASFM model export")
        self.metadata: dict[str, Any] = json.loads(props["nasfm.metadata"])
        self.kind = props["nasfm.kind"]
        self.stage = props["nasfm.stage"]
        self.name = props["nasfm.model"]
        self.layout = props["nasfm.layout"]
        self.feature_names = tuple(json.loads(props["nasfm.feature_names"]))
        self.target_names = tuple(json.loads(props["nasfm.target_names"]))
        self.threshold = float(props["nasfm.threshold"])
        self._output = "probability" if self.is_classifier else "y"
        self._logit = "logit"

    @property
    def is_classifier(self) -> bool:
        return self.kind == "collision"

    @property
    def stem(self) -> str:
        """``<kind>-<stage>-<model>``."""
        return f"{self.kind}-{self.stage}-{self.name}"

    def __repr__(self) -> str:
        return f"OnnxModel({self.stem})"

    def _inputs(self, X: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        F = len(self.feature_names)
        if X.ndim != 2 or X.shape[1] != F:
            raise ValueError(
                f"{self.path}: expects layout {self.layout!r} ({F} features), "
                f"given data of shape {tuple(X.shape)}"
            )
        return X

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Regressors: (N, O) outputs in the targets' units; classifiers: (N,) logits."""
        name = self._logit if self.is_classifier else "y"
        out = self.session.run([name], {"x": self._inputs(X)})[0]
        return out[:, 0] if self.is_classifier else out

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Raw inputs (N, F) -> raw outputs (N, O); a classifier returns (N,) int labels."""
        if self.is_classifier:
            return (self.predict_proba(X) > self.threshold).astype(np.int64)
        return self.session.run(["y"], {"x": self._inputs(X)})[0]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Classifiers: (N,) probability of class 1."""
        if not self.is_classifier:
            raise TypeError(f"{self.stem} is a regressor: use predict()")
        return self.session.run(["probability"], {"x": self._inputs(X)})[0][:, 0]


@dataclasses.dataclass(frozen=True)
class ModelFiles:
    """The models the controller runs (``predictor`` / ``detector`` None: constant velocity /
    no collision override)."""

    policy: Any
    predictor: Any | None
    detector: Any | None


def _load_npz(path: Path) -> Any:
    # The training stack (torch) is imported only for .npz files: a deployment install that
    # runs .onnx files never needs it.
    from ..learn.fastmlp import FastModel
    from ..learn.models import load_model

    return FastModel(load_model(path))


def load_models(
    folder: str | os.PathLike[str],
    fmt: str = "onnx",
    policy: str | None = None,
    predictor: str | None = None,
    collision: str | None = None,
    stage: str | None = None,
) -> ModelFiles:
    """The policy, path predictor and collision detector of a model folder.

    Args:
        folder: the folder of ``.onnx`` (``fmt="onnx"``) or ``.npz`` (``fmt="npz"``) files.
        fmt: ``"onnx"`` (onnxruntime only) or ``"npz"`` (needs torch).
        policy, predictor, collision: a model name (e.g. ``mlp3`` or the file's stem);
            ``predictor="cv"``: constant velocity; ``collision="off"``: no override.
        stage: the policy stage to take where several policies fit (e.g.
            :func:`~nasfm.stages.stage_of_type` of the environment's type).

    Raises:
        ValueError: no such folder, no policy, or an ambiguous choice (one line).
    """
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"{root}: no such model folder")
    if fmt not in ("onnx", "npz"):
        raise ValueError(f"model format {fmt!r}: onnx or npz")
    suffix = f".{fmt}"
    load = OnnxModel if fmt == "onnx" else _load_npz
    policy_path = find_model_file(root, "policy", suffix, policy, stage)
    if policy_path is None:
        raise ValueError(f"{root}: no policy model (policy-<stage>-<model>{suffix})")
    pred = None if predictor == "cv" else find_model_file(root, "predictor", suffix, predictor)
    det = None if collision == "off" else find_model_file(root, "collision", suffix, collision)
    return ModelFiles(
        load(policy_path),
        None if pred is None else load(pred),
        None if det is None else load(det),
    )
