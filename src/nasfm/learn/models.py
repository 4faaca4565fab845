"""The learned models: naive baselines, linear / logistic regression and small MLPs.

One table (:data:`MODELS`) names the models of each kind; one table (:data:`ARCHITECTURES`) gives
the widths, activations and dropouts of every MLP (SPEC §6, §7, §9; the widths are derived from
the thesis's parameter counts):

==========  =======  ==============================  ==========  ========================
kind        name     layers                          activation  dropout (after hidden)
==========  =======  ==============================  ==========  ========================
policy      mlp3     in -> 18 -> 23 -> 3              tanh        0.1, 0.1
policy      mlp5     in -> 18 -> 23 -> 19 -> 15 -> 3  tanh        0.15, 0.1, 0.75, 0.5
predictor   mlp3     10 -> 16 -> 23 -> 1              tanh        -
predictor   mlp5     10 -> 16 -> 23 -> 19 -> 15 -> 1  tanh        -
collision   mlp2     6 -> 30 -> 1 (sigmoid)           relu        -
collision   mlp3     6 -> 30 -> 15 -> 1 (sigmoid)     relu        -
==========  =======  ==============================  ==========  ========================

Outputs are linear for the regressors; the collision MLPs output a logit whose sigmoid is the
probability (the sigmoid is applied in :meth:`Model.predict_proba`, so that training uses the
numerically stable ``BCEWithLogitsLoss``; the parameter count is the same). ``naive`` predicts 0
in the targets' units (no acceleration, no movement) or always class 0; ``linear`` and
``logistic`` are fitted by scikit-learn (as in the thesis) and stored as plain coefficient arrays.

Every model works in standardised units inside (:class:`~nasfm.learn.datasets.Standardisation`
of its dataset's train split): :meth:`Model.predict` takes raw inputs (N, F) and returns raw
outputs (N, O), batched numpy in and out.

**Files.** A model is ONE ``.npz`` file named ``<kind>-<stage>-<model>.npz`` (e.g.
``policy-KL-mlp3.npz``): the weights as arrays (a torch ``state_dict`` tensor by tensor, or the
scikit-learn coefficients), the standardisation arrays, and a JSON document ``metadata`` (kind,
stage, model name, layout and feature names, architecture, parameter count, training config and
history, wall time, dataset hash, metrics, library versions). No pickle: it loads with
``allow_pickle=False``. :func:`load_model` raises :class:`ModelFileError` (``"<path>: <what>"``).

**A file is checked against where it is used.** Its name must agree with the kind and stage in
its metadata (``policy-AB-mlp3.npz`` holds an AB policy: a KL policy copied over it is refused),
and a caller states what it needs (``load_model(path, kind="collision")``, ``stage=``,
``layout=``): a file of another kind, stage or feature layout raises :class:`ModelMismatchError`
(a :class:`ModelFileError`) naming the file, what it holds and what was expected. Weights that are
not finite are refused too.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..io_utils import atomic_path
from ..loaders import InputError, read_npz
from .datasets import Dataset, Kind, Standardisation

__all__ = [
    "ARCHITECTURES",
    "FORMAT",
    "FORMAT_VERSION",
    "MODELS",
    "Architecture",
    "LayoutMismatchError",
    "MLP",
    "Model",
    "ModelFileError",
    "ModelMismatchError",
    "ModelName",
    "check_layout",
    "load_model",
    "make_model",
    "model_filename",
    "model_stem",
    "save_model",
]

FORMAT = "nasfm.model"
FORMAT_VERSION = 1
#: Largest model file read (and its arrays unpacked), bytes: the thesis's models are < 100 kB.
MAX_MODEL_BYTES = 200_000_000


class ModelName(enum.StrEnum):
    NAIVE = "naive"  # predicts 0 / always class 0
    LINEAR = "linear"  # least squares (scikit-learn)
    LOGISTIC = "logistic"  # logistic regression (scikit-learn)
    MLP2 = "mlp2"
    MLP3 = "mlp3"
    MLP5 = "mlp5"


#: The models of each kind, in the order of the thesis's tables.
MODELS: dict[str, tuple[str, ...]] = {
    Kind.POLICY: (ModelName.NAIVE, ModelName.LINEAR, ModelName.MLP3, ModelName.MLP5),
    Kind.PREDICTOR: (ModelName.NAIVE, ModelName.LINEAR, ModelName.MLP3, ModelName.MLP5),
    Kind.COLLISION: (ModelName.NAIVE, ModelName.LOGISTIC, ModelName.MLP2, ModelName.MLP3),
}


@dataclasses.dataclass(frozen=True)
class Architecture:
    """A fully connected network: ``in -> hidden... -> out``."""

    hidden: tuple[int, ...]
    activation: str  # "tanh" | "relu", on every hidden layer
    dropout: tuple[float, ...] = ()  # after each hidden layer's activation (empty: none)
    output: str = "linear"  # "linear" | "sigmoid" (the module outputs the logit)

    def __post_init__(self) -> None:
        if self.dropout and len(self.dropout) != len(self.hidden):
            raise ValueError("dropout: one probability per hidden layer, or none")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r}: one of {', '.join(_ACTIVATIONS)}")

    def to_json(self) -> dict[str, Any]:
        return {
            "hidden": list(self.hidden),
            "activation": self.activation,
            "dropout": list(self.dropout),
            "output": self.output,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Architecture:
        return cls(
            tuple(int(h) for h in data["hidden"]),
            str(data["activation"]),
            tuple(float(p) for p in data["dropout"]),
            str(data["output"]),
        )


_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}

#: SPEC §6 (predictor), §7 (collision), §9 (policy).
ARCHITECTURES: dict[tuple[str, str], Architecture] = {
    (Kind.POLICY, ModelName.MLP3): Architecture((18, 23), "tanh", (0.1, 0.1)),
    (Kind.POLICY, ModelName.MLP5): Architecture((18, 23, 19, 15), "tanh", (0.15, 0.1, 0.75, 0.5)),
    (Kind.PREDICTOR, ModelName.MLP3): Architecture((16, 23), "tanh"),
    (Kind.PREDICTOR, ModelName.MLP5): Architecture((16, 23, 19, 15), "tanh"),
    (Kind.COLLISION, ModelName.MLP2): Architecture((30,), "relu", output="sigmoid"),
    (Kind.COLLISION, ModelName.MLP3): Architecture((30, 15), "relu", output="sigmoid"),
}


class MLP(nn.Module):
    """``Linear -> activation [-> Dropout]`` per hidden layer, then a linear output layer."""

    def __init__(self, n_in: int, n_out: int, arch: Architecture) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = n_in
        for i, h in enumerate(arch.hidden):
            layers += [nn.Linear(width, h), _ACTIVATIONS[arch.activation]()]
            if arch.dropout and arch.dropout[i] > 0:
                layers.append(nn.Dropout(arch.dropout[i]))
            width = h
        layers.append(nn.Linear(width, n_out))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in) standardised inputs -> (N, out) standardised outputs (or logits)."""
        return self.net(x)


class ModelFileError(InputError):
    """A model file that cannot be read; the message is ``"<path>: <what is wrong>"``."""


class ModelMismatchError(ModelFileError):
    """A model file of another kind, stage or layout than its use (or than its own name)."""


class LayoutMismatchError(ValueError):
    """Data with another feature layout than the model's; the message names both."""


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


def model_stem(kind: str, stage: str, name: str) -> str:
    """``"<kind>-<stage>-<model>"``: how a model file is named (without its suffix)."""
    return f"{kind}-{stage}-{name}"


def model_filename(kind: str, stage: str, name: str) -> str:
    """``"<kind>-<stage>-<model>.npz"``."""
    return model_stem(kind, stage, name) + ".npz"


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
        path = path / model_filename(model.kind, model.stage, model.name)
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
    arrays = read_npz(path, MAX_MODEL_BYTES, MAX_MODEL_BYTES, "NASFM model file", ModelFileError)
    try:
        meta = json.loads(str(arrays["metadata"]))
    except KeyError:
        raise ModelFileError(f"{path}: not a NASFM model file (no metadata)") from None
    except json.JSONDecodeError:
        raise ModelFileError(f"{path}: metadata is not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a NASFM model file (format is not {FORMAT!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: model version {meta.get('version')!r} is not supported "
            f"(this nasfm reads version {FORMAT_VERSION})"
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
    head, _, rest = stem.partition("-")
    if head in tuple(Kind):
        named_stage, _, named_model = rest.partition("-")
        model = meta["model"]
        if (head, named_stage) != (meta["kind"], meta["stage"]) or not (
            named_model == model or named_model.startswith(f"{model}-")
        ):
            raise ModelMismatchError(
                f"{path}: holds {held}, {model}, not the {head} {named_stage} {named_model} "
                "its name says: copy the right file, or train it again"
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
