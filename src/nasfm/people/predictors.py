"""The path predictor on real walkers: train on real / simulated / both, score per scene, choose.

Every predictor maps :class:`~nasfm.people.paths.Samples` to the (n, 2) m world-frame
displacement it expects ``horizon`` (30 ticks, 1 s) ahead. Scores per scene, in the units of
the data:

- ``mse``: mean over samples and both axes of the squared error of the displacement at 1 s
  (the thesis's predictor MSE, which is per axis), m²;
- ``fde``: mean Euclidean error at 1 s, m;
- ``ade``: mean Euclidean error over the ticks 1..30, the prediction at tick k being
  ``k / 30`` of the predicted displacement (the predictors give only the end point), m;
- ``ratio``: ``mse / mse`` of constant velocity on the same samples.

*Constant velocity* (``cv``) is the bar: the velocity over the last ``window`` (10) ticks
(what the thesis's input sees), kept for 1 s; for reference, ``cv-last`` keeps the last
tick's velocity and ``cv-1s`` the velocity over the last 30 ticks.

:func:`choose_predictor` is the rule of the learned controller: the controller-ready
predictor with the lowest MSE on the *validation scenes* if that MSE is below ``margin`` ×
constant velocity's there, else constant velocity, with the reason.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..learn.datasets import Dataset, Kind
from ..learn.models import Model
from ..learn.train import TrainConfig, fit
from .paths import Samples, heading_frame, heading_x, thesis_xy

__all__ = [
    "CV",
    "Choice",
    "Predictor",
    "choose_predictor",
    "constant_velocity",
    "heading_predictor",
    "score",
    "score_by_scene",
    "thesis_predictor",
    "train_predictors",
]

CV = "cv"

PredictFn = Callable[[Samples], np.ndarray]


@dataclasses.dataclass(frozen=True)
class Predictor:
    """A named predictor: ``predict(samples) -> (n, 2) m`` displacement at the horizon.

    ``controller_ready``: the learned controller can load it (the thesis's input format or
    constant velocity); ``model``: the trained model behind it, if any.
    """

    name: str
    predict: PredictFn
    trained_on: str = "-"
    controller_ready: bool = True
    model: Model | None = None


def constant_velocity(window: int = 10, horizon: int = 30, name: str = CV) -> Predictor:
    """The displacement over the last ``window`` ticks, scaled to ``horizon`` ticks."""

    def predict(s: Samples) -> np.ndarray:
        return -s.past[:, -1 - window] * (horizon / window)

    return Predictor(name, predict)


def thesis_predictor(model: Model, trained_on: str) -> Predictor:
    """A thesis-format model (one axis' increments -> that axis' displacement), both axes."""

    window = int(model.metadata.get("dataset", {}).get("window", len(model.feature_names)))

    def predict(s: Samples) -> np.ndarray:
        X, _ = thesis_xy(s, window)
        return model.predict(X)[:, 0].reshape(2, s.count).T

    return Predictor(f"{model.name} ({trained_on})", predict, trained_on, True, model)


def heading_predictor(model: Model, every: int = 3) -> Predictor:
    """A heading-format model: its rotated 2-D output back in the world frame."""

    def predict(s: Samples) -> np.ndarray:
        out = model.predict(heading_x(s, every))
        return np.einsum("nji,nj->ni", heading_frame(s), out)  # R^T out

    return Predictor(f"{model.name} heading (real)", predict, "real", False, model)


# ----------------------------------------------------------------------------- scores


def score(pred: np.ndarray, s: Samples) -> dict[str, float]:
    """``mse`` (m²), ``ade``, ``fde`` (m) of predicted displacements (n, 2) on samples."""
    H = s.future.shape[1]
    err_end = pred - s.future[:, -1]
    frac = np.arange(1, H + 1) / H
    err_all = pred[:, None, :] * frac[None, :, None] - s.future
    return {
        "mse": float(np.mean(err_end**2)),
        "ade": float(np.mean(np.linalg.norm(err_all, axis=2))),
        "fde": float(np.mean(np.linalg.norm(err_end, axis=1))),
        "samples": int(s.count),
    }


def score_by_scene(
    predictors: Sequence[Predictor], s: Samples, baseline: Predictor | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """``{scene or "all": {predictor: {mse, ade, fde, samples, ratio}}}`` on the samples.

    ``ratio`` is the MSE over the baseline's (constant velocity) MSE on the same samples.
    """
    baseline = baseline or constant_velocity()
    out: dict[str, dict[str, dict[str, float]]] = {}
    groups = [(str(sc), s.scene == sc) for sc in sorted(set(s.scene.tolist()))]
    for scene, mask in [*groups, ("all", np.ones(s.count, bool))]:
        part = s.take(mask)
        base = score(baseline.predict(part), part)["mse"]
        out[scene] = {}
        for p in predictors:
            row = score(p.predict(part), part)
            row["ratio"] = row["mse"] / base if base > 0 else float("nan")
            out[scene][p.name] = row
    return out


# ----------------------------------------------------------------------------- selection


@dataclasses.dataclass(frozen=True)
class Choice:
    """What :func:`choose_predictor` decided: ``name`` (``"cv"`` or a predictor), and why."""

    name: str
    reason: str
    val_mse: float
    cv_val_mse: float
    ratio: float

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def choose_predictor(
    val_mse: Mapping[str, float],
    cv_val_mse: float,
    ready: Mapping[str, bool] | None = None,
    margin: float = 1.0,
    val_scenes: Sequence[str] = (),
) -> Choice:
    """The learned controller's predictor: the best learned one on validation, if it beats cv.

    Args:
        val_mse: m², each learned predictor's MSE on the validation scenes.
        cv_val_mse: m², constant velocity's MSE on the same samples.
        ready: whether the controller can load each predictor (default: all can).
        margin: a learned predictor must reach ``mse < margin * cv_val_mse``.
        val_scenes: named in the reason.
    """
    where = f"validation scenes {', '.join(val_scenes)}" if val_scenes else "validation"
    ready = ready or {}
    usable = {n: m for n, m in val_mse.items() if ready.get(n, True) and np.isfinite(m)}
    best_any = min(val_mse, key=val_mse.__getitem__) if val_mse else None
    if not usable:
        return Choice(CV, f"no learned predictor to compare on {where}", cv_val_mse, cv_val_mse, 1)
    best = min(usable, key=usable.__getitem__)
    ratio = usable[best] / cv_val_mse if cv_val_mse > 0 else float("inf")
    note = ""
    if best_any is not None and best_any != best and val_mse[best_any] < usable[best]:
        r_any = val_mse[best_any] / cv_val_mse
        note = f"; {best_any} did better ({r_any:.3f}) but the controller cannot load it yet"
    if ratio < margin:
        reason = f"{best} has {ratio:.3f} x the MSE of constant velocity on {where}{note}"
        return Choice(best, reason, usable[best], cv_val_mse, ratio)
    reason = (
        f"no learned predictor beats constant velocity on {where}: the best, {best}, "
        f"has {ratio:.3f} x its MSE (needs < {margin:g}){note}"
    )
    return Choice(CV, reason, cv_val_mse, cv_val_mse, 1.0)


# ----------------------------------------------------------------------------- training


def train_predictors(
    datasets: Mapping[str, Dataset],
    models: Sequence[str] = ("linear", "mlp3", "mlp5"),
    config: TrainConfig = TrainConfig(epochs=30, early_stopping=True, patience=5),
    heading: Dataset | None = None,
) -> list[Predictor]:
    """Train the thesis's predictors on each dataset (and the heading one), as predictors.

    Args:
        datasets: ``{trained_on: thesis-format dataset}``, e.g. ``real``, ``sim``, ``both``.
        models: from :data:`nasfm.learn.models.MODELS` of the predictor kind.
        config: training settings (early stopping on each dataset's val split).
        heading: the heading-format real dataset, or None.
    """
    out = []
    for trained_on, ds in datasets.items():
        for name in models:
            out.append(thesis_predictor(fit(Kind.PREDICTOR, name, ds, config), trained_on))
    if heading is not None:
        for name in models:
            out.append(heading_predictor(fit(Kind.PREDICTOR, name, heading, config)))
    return out
