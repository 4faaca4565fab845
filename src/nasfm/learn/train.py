"""Training: one loop for every torch model, scikit-learn for the linear baselines, metrics.

The MLP loop (:func:`fit_torch`) serves the regressors (MSE on standardised targets) and the
collision classifiers (binary cross-entropy on logits): Adam, lr 5e-4, betas (0.9, 0.999),
batch 512, 400 epochs (SPEC §6, §9; thesis 5.1.3). Top to bottom it:

1. seeds: ``torch.manual_seed(seed)`` (weights, dropout) and a ``numpy`` Generator of ``seed``
   (the shuffling); turns on ``torch.use_deterministic_algorithms`` and a fixed thread count, so
   two runs with the same seed give bit-identical weights on a CPU (restored afterwards). By
   default (``engine="fused"``) the epochs run in :mod:`nasfm.learn.fused`'s numba kernel
   instead: the same network, losses and Adam, its dropout masks counter-based draws of the
   seed, 5-6x faster on these small networks; ``engine="torch"`` is the reference loop;
2. per epoch: shuffles the train split, steps Adam over batches, records the mean batch loss
   (with dropout active, as Keras reports it) and the validation loss (eval mode);
3. optionally stops early when the validation loss has not improved for ``patience`` epochs,
   and then restores the best epoch's weights.

The class imbalance of the collision set (≈ 85/15 %) makes an unweighted classifier say "no
collision" too often at the run-time threshold P > 0.5; by default the positive class is weighted
by ``n_neg / n_pos`` of the train split (``class_weight="balanced"``, also for the logistic
regression). ``near_weight`` > 0 weights a policy's squared error by how close the state lies to
a person or a surface (:func:`~nasfm.learn.loss.near_weights`); it is off by default: on the KL
stage of a quick run (DAgger, 25 validation episodes) weight 2 gave 5 episodes with contact
against 1 without.
Metrics (:func:`evaluate`) are in the targets' units: MSE and skill ``1 - MSE / MSE_naive`` for
the regressors; accuracy, precision, recall and ROC-AUC at the
model's threshold for the classifiers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator, Sequence
from typing import Any, Literal

import numpy as np
import sklearn
import torch
from pydantic import Field
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from sklearn.linear_model import LinearRegression, LogisticRegression
from sklearn.metrics import roc_auc_score

from .. import __version__ as nasfm_version
from ..config import Frozen
from .datasets import PARTS, Dataset, Kind
from .fused import LOSS_BCE, LOSS_MSE, fit_fused
from .loss import near_weights, warm_start
from .models import MODELS, Model, ModelName, make_model
from .torch_loop import torch_loop

__all__ = [
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "fit",
    "fit_torch",
    "near_weights",
    "train_all",
]


class TrainConfig(Frozen):
    """How to train (thesis 5.1.3: Adam, lr 5e-4, betas (0.9, 0.999), batch 512, 400 epochs)."""

    epochs: int = Field(400, ge=1, description="passes over the train split")
    lr: float = Field(5e-4, gt=0, description="Adam learning rate")
    betas: tuple[float, float] = Field((0.9, 0.999), description="Adam betas")
    batch_size: int = Field(512, ge=1, description="samples per step")
    seed: int = Field(0, ge=0, description="seed of the weights, dropout and shuffling")
    early_stopping: bool = Field(False, description="stop when the val loss stops improving")
    patience: int = Field(20, ge=1, description="epochs without improvement before stopping")
    threads: int = Field(1, ge=1, description="CPU threads (small models: 1-2)")
    engine: Literal["fused", "torch"] = Field(
        "fused",
        description="the MLPs' training loop: one numba kernel per epoch (fused, 5-6x faster "
        "on these networks) or torch autograd with torch.optim.Adam (the reference)",
    )
    class_weight: Literal["balanced", "none"] = Field(
        "balanced", description="classifiers: weight the positive class by n_neg / n_pos"
    )
    near_weight: float = Field(
        0.0,
        ge=0,
        description="policies: extra loss weight of the states near a person or a surface "
        "(sample weight 1 + near_weight * min(|F_h| / A_h + |F_o| / A_o, 2); 0: none)",
    )


@dataclasses.dataclass
class TrainResult:
    """What :func:`train_all` returns: the models and their metrics."""

    models: dict[str, Model]
    metrics: dict[str, dict[str, dict[str, float]]]  # model -> split -> metric -> value


def _pos_weight(y: np.ndarray, config: TrainConfig) -> float:
    pos = float(np.count_nonzero(y > 0.5))
    if config.class_weight == "none" or pos == 0:
        return 1.0
    return (y.size - pos) / pos


def fit_torch(
    model: Model,
    dataset: Dataset,
    config: TrainConfig = TrainConfig(),
    on_epoch: Any = None,
) -> dict[str, Any]:
    """Train an MLP model in place on the dataset's train split (``config.engine``: the fused
    numba loop of :mod:`nasfm.learn.fused`, or torch's).

    Args:
        model: from :func:`~nasfm.learn.models.make_model` (its ``module`` is trained).
        dataset: the data (standardised here with the model's statistics).
        config: optimiser, epochs, seed, early stopping, threads.
        on_epoch: called as ``on_epoch(epoch, train_loss, val_loss)`` after every epoch.

    Returns:
        ``{"train_loss": [...], "val_loss": [...], "epochs_run", "best_epoch",
        "pos_weight"}``; losses in standardised units (MSE) or BCE.
    """
    module = model.module
    if module is None:
        raise ValueError(f"{model.stem} has no torch module")
    std = model.standardisation

    def tensors(part: str) -> tuple[torch.Tensor, torch.Tensor]:
        X, Y = dataset.part(part)
        Ys = Y if model.is_classifier else std.y(Y)
        return (
            torch.from_numpy(std.x(X).astype(np.float32)),
            torch.from_numpy(np.asarray(Ys, dtype=np.float32)),
        )

    x_train, y_train = tensors("train")
    x_val, y_val = tensors("val")
    n = x_train.shape[0]
    if n == 0:
        raise ValueError(f"dataset {dataset.name}: the train split is empty")
    if config.early_stopping and x_val.shape[0] == 0:
        raise ValueError(f"dataset {dataset.name}: early stopping needs a validation split")
    pos_weight = 1.0
    if model.is_classifier:
        pos_weight = _pos_weight(y_train.numpy(), config)
        loss_fn: torch.nn.Module = torch.nn.BCEWithLogitsLoss(
            pos_weight=torch.tensor([pos_weight], dtype=torch.float32)
        )
    else:
        loss_fn = torch.nn.MSELoss()
    w_train = None
    if config.near_weight > 0 and not model.is_classifier:
        w = near_weights(model.feature_names, dataset.part("train")[0], config.near_weight)
        w_train = torch.from_numpy(w.astype(np.float32))

    if config.engine == "fused":
        parts = {"train": (x_train.numpy(), y_train.numpy()), "val": (x_val.numpy(), y_val.numpy())}
        code = LOSS_BCE if model.is_classifier else LOSS_MSE
        weights = None if w_train is None else w_train.numpy()
        history = fit_fused(module, parts, config, code, pos_weight, weights, on_epoch)
        history["pos_weight"] = pos_weight
        return history
    history = torch_loop(module, loss_fn, (x_train, y_train), (x_val, y_val), w_train, config,
                         on_epoch)  # fmt: skip
    history["pos_weight"] = pos_weight
    return history


# ----------------------------------------------------------------------------- scikit-learn


def _fit_sklearn(model: Model, dataset: Dataset, config: TrainConfig) -> dict[str, Any]:
    std = model.standardisation
    X, Y = dataset.part("train")
    Xs = std.x(X)
    if model.name == ModelName.LINEAR:
        reg = LinearRegression().fit(Xs, std.y(Y))
        coef, intercept = np.atleast_2d(reg.coef_), np.atleast_1d(reg.intercept_)
        info: dict[str, Any] = {"solver": "least squares (sklearn LinearRegression)"}
    else:
        y = (Y[:, 0] > 0.5).astype(np.int64)
        weight = None if config.class_weight == "none" else "balanced"
        if np.unique(y).size < 2:
            raise ValueError(f"dataset {dataset.name}: the train split holds only one class")
        clf = LogisticRegression(class_weight=weight, max_iter=1000).fit(Xs, y)
        coef, intercept = clf.coef_, clf.intercept_
        info = {"solver": "lbfgs (sklearn LogisticRegression)", "class_weight": weight}
    model.weights = {
        "coef": np.asarray(coef, dtype=np.float64),
        "intercept": np.asarray(intercept, dtype=np.float64),
    }
    return info


# ----------------------------------------------------------------------------- metrics


def evaluate(model: Model, dataset: Dataset) -> dict[str, dict[str, float]]:
    """Metrics per split, in the targets' units.

    Regressors: ``mse`` (mean over samples and outputs), ``mse_naive`` (of predicting 0) and
    ``skill = 1 - mse / mse_naive``. Classifiers: ``accuracy``, ``precision``, ``recall``
    (of class 1, at the model's threshold), ``roc_auc`` (0.5 for a constant score; NaN for a
    split with one class), ``positive_rate`` (of the labels).
    """
    out: dict[str, dict[str, float]] = {}
    for part in PARTS:
        X, Y = dataset.part(part)
        if X.shape[0] == 0:
            continue
        if model.is_classifier:
            out[part] = _classification_metrics(model.predict_proba(X), Y[:, 0] > 0.5, model)
        else:
            mse = float(np.mean((model.predict(X) - Y) ** 2))
            naive = float(np.mean(Y**2))
            skill = 1.0 - mse / naive if naive > 0 else float("nan")
            out[part] = {"mse": mse, "mse_naive": naive, "skill": skill}
    return out


def _classification_metrics(p: np.ndarray, y: np.ndarray, model: Model) -> dict[str, float]:
    pred = p > model.threshold
    tp = int(np.count_nonzero(pred & y))
    fp = int(np.count_nonzero(pred & ~y))
    fn = int(np.count_nonzero(~pred & y))
    both = 0 < np.count_nonzero(y) < y.size
    return {
        "accuracy": float(np.mean(pred == y)),
        "precision": tp / (tp + fp) if tp + fp else 0.0,
        "recall": tp / (tp + fn) if tp + fn else 0.0,
        "roc_auc": float(roc_auc_score(y, p)) if both else float("nan"),
        "positive_rate": float(np.mean(y)),
    }


# ----------------------------------------------------------------------------- one model, all


def fit(
    kind: str,
    name: str,
    dataset: Dataset,
    config: TrainConfig = TrainConfig(),
    on_epoch: Any = None,
    init: Model | None = None,
) -> Model:
    """Build, train and evaluate one model; its metadata gets training, history and metrics.

    ``init``: a trained MLP of the same kind, architecture and features to start from (a warm
    start: its weights and its standardisation are copied, so the inputs mean what they meant
    to it; DAgger's later iterations fine-tune the last policy this way).
    """
    model = make_model(kind, name, dataset, seed=config.seed)
    t0 = time.perf_counter()
    training: dict[str, Any] = {"seed": config.seed}
    if init is not None:
        warm_start(model, init)
        training["warm_start"] = init.stem
    if model.module is not None:
        history = fit_torch(model, dataset, config, on_epoch)
        training.update(config.model_dump(mode="json"))
        training["optimizer"] = "Adam"
        training["loss"] = "bce_with_logits" if model.is_classifier else "mse (standardised)"
        training["history"] = {k: history.pop(k) for k in ("train_loss", "val_loss")}
        training.update(history)
    elif name != ModelName.NAIVE:
        training.update(_fit_sklearn(model, dataset, config))
    training["wall_time_s"] = time.perf_counter() - t0
    training["threads"] = config.threads
    training["versions"] = _versions()
    model.metadata["training"] = training
    model.metadata["metrics"] = evaluate(model, dataset)
    return model


def _versions() -> dict[str, str]:
    return {
        "nasfm": str(nasfm_version),
        "torch": torch.__version__,
        "sklearn": sklearn.__version__,
        "numpy": np.__version__,
    }


def train_all(
    kind: str,
    dataset: Dataset,
    epochs: int | None = None,
    seed: int = 0,
    models: Sequence[str] | None = None,
    config: TrainConfig | None = None,
    progress: bool = False,
    init: dict[str, Model] | None = None,
) -> TrainResult:
    """Train every model of a kind (or those named) on a dataset; metrics per split.

    Args:
        kind: ``"policy"``, ``"predictor"`` or ``"collision"`` (must match the dataset).
        dataset: the data.
        epochs: overrides ``config.epochs``.
        seed: overrides ``config.seed``.
        models: names from :data:`~nasfm.learn.models.MODELS` (default: all of the kind).
        config: training settings (default :class:`TrainConfig`).
        progress: draw a rich progress bar with the validation loss per epoch.
        init: per model name, a trained model to start from (:func:`fit`'s warm start).
    """
    kind = Kind(kind)
    if dataset.kind != kind:
        raise ValueError(f"dataset {dataset.name} is a {dataset.kind} dataset, not {kind}")
    names = tuple(str(n) for n in (models or MODELS[kind]))
    for name in names:
        if name not in MODELS[kind]:
            raise ValueError(f"unknown {kind} model {name!r}: one of {', '.join(MODELS[kind])}")
    config = config or TrainConfig()
    changes: dict[str, Any] = {"seed": seed}
    if epochs is not None:
        changes["epochs"] = epochs
    config = config.model_copy(update=changes)
    TrainConfig.model_validate(config.model_dump())  # the overrides are validated too

    trained: dict[str, Model] = {}
    with _progress(progress) as bar:
        for name in names:
            on_epoch = None
            if bar is not None:
                is_mlp = name not in (ModelName.NAIVE, ModelName.LINEAR, ModelName.LOGISTIC)
                total = config.epochs if is_mlp else 1
                task = bar.add_task(f"{dataset.name}-{name}", total=total, loss="")

                def on_epoch(epoch: int, tr: float, val: float, task: Any = task) -> None:
                    bar.update(task, completed=epoch + 1, loss=f"train {tr:.4g} val {val:.4g}")

            start = (init or {}).get(name)
            trained[name] = fit(kind, name, dataset, config, on_epoch, start)
            if bar is not None:
                bar.update(task, completed=bar.tasks[task].total)
    return TrainResult(trained, {n: m.metadata["metrics"] for n, m in trained.items()})


@contextlib.contextmanager
def _progress(enabled: bool) -> Iterator[Any]:
    if not enabled:
        yield None
        return

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[loss]}"),
    )
    with Progress(*columns, console=Console(stderr=True)) as bar:
        yield bar
