"""Model files: one `.npz` per model, written atomically, checked against their use on load."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ...io_utils import atomic_path, safe_child
from ...loaders import read_tagged_npz
from ...stages import model_stem
from ..datasets import Kind, Standardisation
from .architectures import (
    FORMAT,
    FORMAT_VERSION,
    MAX_MODEL_BYTES,
    MLP,
    Architecture,
    ModelFileError,
    ModelMismatchError,
    ModelName,
)
from .model import Model

# ----------------------------------------------------------------------------- files


def _weight_arrays(model: Model) -> dict[str, np.ndarray]:
    if model.module is not None:
        return {k: v.detach().cpu().numpy().copy() for k, v in model.module.state_dict().items()}
    return {k: np.asarray(v, dtype=np.float64) for k, v in model.weights.items()}


def save_model(model: Model, path: str | os.PathLike[str]) -> Path:
    """Write a model to one ``.npz`` file, atomically.

    Args:
        model: the model.
        path: the file, or an existing folder (then the file is
            ``<folder>/<kind>-<stage>-<model>.npz``). A missing ``.npz`` suffix is added.

    Returns:
        The file written.
    """
    path = Path(path)
    if path.is_dir():
        stem = model_stem(model.kind, model.stage, model.name)
        path = safe_child(path, stem, "model <kind>-<stage>-<name>", ".npz")
    elif path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    arrays = {f"param.{k}": v for k, v in _weight_arrays(model).items()}
    arrays.update(model.standardisation.arrays())
    arrays["metadata"] = np.array(json.dumps(model.metadata))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    model.path = path
    return path


def _resolve(path: Path) -> Path:
    if not path.exists() and path.suffix != ".npz":
        candidate = path.with_name(path.name + ".npz")
        if candidate.exists():
            return candidate
    return path


def load_model(
    path: str | os.PathLike[str],
    kind: str | None = None,
    stage: str | None = None,
    layout: str | None = None,
) -> Model:
    """Read a model written by :func:`save_model` (the ``.npz`` suffix may be left out).

    Args:
        path: the file.
        kind: the kind the caller needs (``policy``, ``predictor``, ``collision``), or None.
        stage: the stage the caller needs (``AB``, ``KL``, ...), or None.
        layout: the feature layout the caller needs, or None.

    Raises:
        ModelFileError: ``"<path>: <what is wrong>"``; :class:`ModelMismatchError` for a file
            of another kind, stage or layout than asked, or than its file name says.
    """
    path = _resolve(Path(path))
    arrays, meta = read_tagged_npz(
        path, MAX_MODEL_BYTES, "model", FORMAT, FORMAT_VERSION, ModelFileError
    )
    try:
        for k in ("kind", "stage", "model", "layout"):
            if not isinstance(meta[k], str):
                raise TypeError(f"metadata {k!r} is not a string")
        _check_use(path, meta, kind, stage, layout)
        std = Standardisation.from_arrays(arrays)
        params = {k[len("param.") :]: v for k, v in arrays.items() if k.startswith("param.")}
        for name, arr in params.items():
            if not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
                raise ValueError(f"weights {name!r} are not finite numbers")
        module, weights = _build(meta, params)
    except KeyError as exc:
        raise ModelFileError(f"{path}: missing {exc.args[0]!r}") from None
    except (TypeError, ValueError, RuntimeError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(f"{path}: bad model ({_first_line(exc)})") from None
    model = Model(meta, std, weights, module)
    model.path = path
    return model


def _build(
    meta: dict[str, Any], params: dict[str, np.ndarray]
) -> tuple[MLP | None, dict[str, np.ndarray]]:
    """The torch module (MLPs) or the coefficient arrays (linear models) of a model file."""
    arch = meta["architecture"]
    F, O = len(meta["feature_names"]), len(meta["target_names"])
    module = None
    weights: dict[str, np.ndarray] = {}
    if arch["type"] == "mlp":
        module = MLP(F, O, Architecture.from_json(arch))
        state = {k: torch.from_numpy(np.asarray(v)) for k, v in params.items()}
        module.load_state_dict(state, strict=True)
        module.eval()
    elif arch["type"] in (ModelName.LINEAR, ModelName.LOGISTIC):
        weights = {k: np.asarray(params[k], dtype=np.float64) for k in ("coef", "intercept")}
        if weights["coef"].shape != (O, F) or weights["intercept"].shape != (O,):
            raise ValueError("coefficient arrays do not match the feature and target names")
    elif arch["type"] != ModelName.NAIVE:
        raise ValueError(f"unknown architecture type {arch['type']!r}")
    return module, weights


def _check_use(
    path: Path, meta: dict[str, Any], kind: str | None, stage: str | None, layout: str | None
) -> None:
    """Refuse a file whose kind / stage / layout differs from its name's or from its use's."""
    held = f"a {meta['kind']} model of stage {meta['stage']} (layout {meta['layout']!r})"
    stem = path.name.removesuffix(".npz")
    if stem.partition("-")[0] in tuple(Kind):
        # the name is compared with the identity the metadata gives, never parsed back: a stage
        # name may hold a hyphen itself (``predictor-real-1s-mlp3``)
        model = meta.get("variant", meta["model"])  # a trained variant must keep its name
        named = model_stem(meta["kind"], meta["stage"], model)
        base = model_stem(meta["kind"], meta["stage"], meta["model"])
        if not (stem == named or (model == meta["model"] and stem.startswith(f"{base}-"))):
            raise ModelMismatchError(
                f"{path}: holds {held}, {model} (its file is {named}.npz), not what the name "
                f"{stem} says: copy the right file, or train it again"
            )
    wanted = {"kind": kind, "stage": stage, "layout": layout}
    for key, value in wanted.items():
        if value is not None and meta[key] != str(value):
            raise ModelMismatchError(
                f"{path}: holds {held}, but a {key} {str(value)!r} model is needed here"
            )


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
