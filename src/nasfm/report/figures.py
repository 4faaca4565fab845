"""The thesis's learning figures, redrawn from this run's models, datasets and demonstrations.

:func:`learning_figures` draws, for whatever exists on disk (a missing or unreadable model,
dataset or episode is skipped with a log line; a figure that fails is left out, never the report):

=========  ================================================================================
thesis     what
=========  ================================================================================
Fig. 5.2   path predictor: predicted vs true displacement 1 s ahead (x axis), every model,
           a few hundred consecutive test samples of one trajectory
Fig. 5.5   collision detector: P(collision within 1 s), raw and thresholded, vs the label,
           ~600 consecutive test frames spanning several collision trajectories
Fig. 5.6   histogram of the drone-companion distance (to the centre point, 1.2 m above the
           ground) over every expert frame of the A, B, D, K, L and C demonstrations, with the
           metric's radii d_C, d_B, d_A marked
Fig. 6.4   stage AB policies on a type-A test trajectory: a_x, every model vs the target
Fig. 6.5   stage D policies: a_x
Fig. 6.8   stage KL policies: a_z (the thesis is y-up, so its "y component" is our z, SPEC §1)
Fig. 6.9   stage Lab policies: a_x
=========  ================================================================================

Inputs follow ``nasfm reproduce``'s layout: models ``<models_dir>/<kind>-<stage>-<model>.npz``,
datasets ``<datasets_dir>/<kind>-<stage>.npz``, episodes ``<demos_dir>/<TYPE>/<split>/*.parquet``.
Which test samples a curve shows is chosen in :mod:`.segments`. PNGs are drawn on an Agg
canvas (no global pyplot state) and written atomically.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..config import FeatureParams
from ..episodes.store import StoreError, read_episode_table
from ..io_utils import atomic_path
from ..learn.datasets import DatasetError, load_dataset
from ..learn.models import MODELS, check_layout
from ..learn.modelset import models_of
from ..world.metric import MetricParams
from .segments import collision_segment, path_segment, policy_segment

__all__ = [
    "DISTANCE_TYPES",
    "POLICY_FIGURES",
    "collision_figure",
    "distance_histogram",
    "learning_figures",
    "path_prediction_figure",
    "policy_figure",
]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]

#: Policy stage -> (thesis figure, target column, environment type of the segment or None, note).
POLICY_FIGURES: dict[str, tuple[str, str, str | None, str]] = {
    "AB": ("6.4", "a_x", "A", "x component of the acceleration"),
    "D": ("6.5", "a_x", "D", "x component of the acceleration"),
    "KL": ("6.8", "a_z", None, "vertical component; the thesis's y, as it is y-up"),
    "Lab": ("6.9", "a_x", None, "x component of the acceleration"),
}

#: Environment types whose expert frames make the distance histogram (thesis 5.3: AB, D, KL, C).
DISTANCE_TYPES: tuple[str, ...] = ("A", "B", "D", "K", "L", "C")

#: Share of the expert's frames the thesis put inside each radius (5.3).
THESIS_QUANTILES = {"d_c": 0.02, "d_b": 0.80, "d_a": 0.90}

#: Consecutive test samples per curve figure.
SEGMENT = 300
COLLISION_SEGMENT = 600

_COLOURS = {"target": "black", "naive": "0.55", "linear": "tab:blue", "logistic": "tab:blue",
            "mlp2": "tab:orange", "mlp3": "tab:green", "mlp5": "tab:red",
            "mlp3-wide": "tab:purple"}  # fmt: skip
_DPI = 110


# ----------------------------------------------------------------------------- loading


def _load_models(models_dir: PathLike | None, kind: str, stage: str, dataset: Any) -> dict:
    """``{model name: model}`` of one kind and stage, in the thesis's order (the model set's
    reader); files that cannot be read or do not take the dataset's columns are skipped."""
    out = {}
    for name, model in models_of(models_dir, kind, stage, tuple(MODELS[kind])).items():
        try:
            check_layout(model, dataset)
        except ValueError as exc:  # LayoutMismatchError
            log.warning("figures: skipping %s", exc)
            continue
        out[name] = model
    return out


def _load_dataset(datasets_dir: PathLike | None, kind: str, stage: str) -> Any:
    if datasets_dir is None:
        return None
    path = Path(datasets_dir) / f"{kind}-{stage}.npz"
    if not path.is_file():
        return None
    try:
        return load_dataset(path)
    except DatasetError as exc:
        log.warning("figures: skipping %s", exc)
        return None


# ----------------------------------------------------------------------------- drawing


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)


def _boundaries(ax: Any, starts: Sequence[int]) -> None:
    for s in starts:
        ax.axvline(s, color="0.7", linestyle=":", linewidth=0.8)


def _regression_label(name: str, model: Any) -> str:
    skill = model.metadata.get("metrics", {}).get("test", {}).get("skill")
    return name if skill is None else f"{name} (test skill {skill:.3f})"


def _curves(
    path: Path,
    models: dict,
    X: np.ndarray,
    y: np.ndarray,
    column: int,
    starts: Sequence[int],
    title: str,
    ylabel: str,
    truth: str,
) -> None:
    """Target and every model's prediction of one output column over a segment."""
    fig = Figure(figsize=(9, 3.8))
    ax = fig.add_subplot()
    frames = np.arange(y.size)
    ax.plot(frames, y, color=_COLOURS["target"], linewidth=2.0, label=truth)
    for name, model in models.items():
        pred = np.asarray(model.predict(X))[:, column]
        ax.plot(frames, pred, color=_COLOURS.get(name), linewidth=1.1,
                label=_regression_label(name, model))  # fmt: skip
    # The target sets the scale: a wild model leaves the axes (its skill is in the legend).
    lo, hi = float(np.min(y)), float(np.max(y))
    pad = 0.3 * max(hi - lo, 1e-3)
    ax.set_ylim(lo - pad, hi + pad)
    _boundaries(ax, starts)
    ax.set_xlabel("test sample (consecutive frames, 30 Hz; dotted: next trajectory)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=min(len(models) + 1, 5), loc="best", framealpha=0.8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def path_prediction_figure(
    path: PathLike, models: dict, dataset: Any, length: int = SEGMENT
) -> str:
    """Thesis Fig. 5.2: predicted vs true displacement 1 s ahead, every model; the caption.

    Args:
        path: the PNG to write.
        models: ``{name: Model}`` of kind ``predictor``.
        dataset: the ``predictor-paths`` dataset (its test split).
        length: consecutive samples shown.
    """
    idx, starts = path_segment(dataset, length)
    if idx.size == 0:
        raise ValueError("the path dataset has no test samples")
    horizon = dataset.info.get("horizon_frames", 30) / 30
    _curves(Path(path), models, dataset.X[idx], dataset.Y[idx, 0], 0, starts,
            f"Human path prediction: displacement along x over the next {horizon:g} s",
            "displacement 1 s ahead (m)", "truth")  # fmt: skip
    return (f"Figure 5.2 (thesis) — human path predictor: predicted vs true displacement "
            f"{horizon:g} s ahead along x, {', '.join(models)} vs the truth, {idx.size} "
            f"consecutive test samples")  # fmt: skip


def policy_figure(
    path: PathLike, models: dict, dataset: Any, stage: str, length: int = SEGMENT
) -> str:
    """Thesis Figs. 6.4 / 6.5 / 6.8 / 6.9: one acceleration component, every model vs the target.

    Args:
        path: the PNG to write.
        models: ``{name: Model}`` of kind ``policy`` for ``stage``.
        dataset: the ``policy-<stage>`` dataset (its test split).
        stage: ``"AB"``, ``"D"``, ``"KL"`` or ``"Lab"`` (:data:`POLICY_FIGURES`).
        length: consecutive frames shown.
    """
    number, target, env_type, note = POLICY_FIGURES[stage]
    column = list(dataset.target_names).index(target)
    idx, starts = policy_segment(dataset, env_type, length)
    if idx.size == 0:
        raise ValueError(f"the {stage} policy dataset has no test samples")
    types = sorted({dataset.sources[s].env_type for s in np.unique(dataset.source[idx])})
    _curves(Path(path), models, dataset.X[idx], dataset.Y[idx, column], column, starts,
            f"Stage {stage} policies: {target} ({note})", f"{target} (m/s²)",
            "target (expert)")  # fmt: skip
    return (f"Figure {number} (thesis) — stage {stage} policies: predicted vs expert {target} "
            f"({note}), {', '.join(models)}, {idx.size} consecutive test frames of type "
            f"{'/'.join(types)}")  # fmt: skip


def collision_figure(
    path: PathLike, models: dict, dataset: Any, length: int = COLLISION_SEGMENT
) -> str:
    """Thesis Fig. 5.5: P(collision), raw and thresholded, vs the label, one panel per model.

    The naive model (always 0) is drawn only when it is the only one.
    """
    idx, starts = collision_segment(dataset, length)
    if idx.size == 0:
        raise ValueError("the collision dataset has no test samples")
    shown = {k: m for k, m in models.items() if k != "naive"} or models
    X, label = dataset.X[idx], dataset.Y[idx, 0]
    frames = np.arange(idx.size)
    fig = Figure(figsize=(9, 1.2 + 1.7 * len(shown)))
    axes = fig.subplots(len(shown), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (name, model) in zip(axes, shown.items(), strict=True):
        p = np.asarray(model.predict_proba(X), dtype=np.float64)
        acc = model.metadata.get("metrics", {}).get("test", {}).get("accuracy")
        head = name if acc is None else f"{name} (test accuracy {100 * acc:.1f} %)"
        ax.fill_between(frames, label, step="mid", color="0.85", label="label")
        ax.plot(frames, p, color=_COLOURS.get(name, "tab:red"), linewidth=1.0, label="raw")
        ax.step(frames, (p > model.threshold).astype(float), where="mid", color="black",
                linewidth=0.8, linestyle="--", label=f"> {model.threshold:g}")  # fmt: skip
        _boundaries(ax, starts)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("P(collision)")
        ax.set_title(head, fontsize=9, loc="left")
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    axes[-1].set_xlabel("test frame (consecutive; dotted: next trajectory)")
    _save(fig, Path(path))
    n_traj = len(starts) + 1
    return (f"Figure 5.5 (thesis) — collision detector: predicted probability of a collision "
            f"within 1 s, raw and thresholded, vs the label, {', '.join(shown)}, {idx.size} "
            f"consecutive test frames spanning {n_traj} trajectories")  # fmt: skip


def _expert_distances(demos_dir: Path, types: Sequence[str]) -> tuple[np.ndarray, dict]:
    """Drone-companion centre distances (m) of every expert frame, and episodes per type."""

    out, counts = [], {}
    for env_type in types:
        for f in sorted((demos_dir / env_type).glob("**/*.parquet")):
            try:
                table = read_episode_table(f)
            except StoreError as exc:
                log.warning("figures: skipping %s", exc)
                continue
            meta = table.schema.metadata or {}
            if not meta.get(b"nasfm.controller", b"").decode().startswith("expert"):
                continue

            def col(name: str, table: Any = table) -> np.ndarray:
                return np.asarray(table.column(name).to_numpy(), dtype=np.float64)

            d = np.sqrt((col("drone_x") - col("companion_x")) ** 2
                        + (col("drone_y") - col("companion_y")) ** 2
                        + (col("drone_z") - FeatureParams().centre_height) ** 2)  # fmt: skip
            out.append(d)
            counts[env_type] = counts.get(env_type, 0) + 1
    return (np.concatenate(out) if out else np.zeros(0)), counts


def distance_histogram(
    path: PathLike,
    demos_dir: PathLike,
    types: Sequence[str] = DISTANCE_TYPES,
    metric: MetricParams = MetricParams(),
) -> str | None:
    """Thesis Fig. 5.6: histogram of the expert's distance to the companion; the caption.

    Returns:
        The caption, or None when ``demos_dir`` holds no expert episode of ``types``.
    """
    d, counts = _expert_distances(Path(demos_dir), types)
    if d.size == 0:
        return None
    top = float(min(max(np.quantile(d, 0.995), metric.d_a + 1.0), 20.0))
    fig = Figure(figsize=(8, 3.8))
    ax = fig.add_subplot()
    ax.hist(np.minimum(d, top), bins=np.arange(0.0, top + 0.05, 0.05), color="tab:blue",
            alpha=0.8)  # fmt: skip
    for key, style in (("d_c", "tab:red"), ("d_b", "tab:orange"), ("d_a", "tab:green")):
        r = getattr(metric, key)
        share = float(np.mean(d < r))
        ax.axvline(r, color=style, linewidth=1.5,
                   label=f"d_{key[-1].upper()} = {r:g} m: {100 * share:.1f} % of frames closer "
                         f"(thesis {100 * THESIS_QUANTILES[key]:.0f} %)")  # fmt: skip
    ax.set_xlabel(f"drone – companion centre point distance (m; last bin: ≥ {top:.1f} m)")
    ax.set_ylabel("frames")
    ax.set_title(f"Expert demonstrations: {d.size:,} frames", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, Path(path))
    per_type = ", ".join(f"{t} {n}" for t, n in counts.items())
    h = FeatureParams().centre_height
    return (f"Figure 5.6 (thesis) — histogram of the drone–companion distance (to the centre "
            f"point, {h:g} m above the ground) over all {d.size:,} frames "
            f"of the expert demonstrations (episodes: {per_type}), with the metric's d_C, d_B "
            f"and d_A marked")  # fmt: skip


# ----------------------------------------------------------------------------- all of them


def learning_figures(
    figs_dir: PathLike,
    models_dir: PathLike | None,
    datasets_dir: PathLike | None,
    demos_dir: PathLike | None,
) -> list[tuple[str, Path]]:
    """Draw every learning figure whose inputs exist (see the module notes).

    Args:
        figs_dir: where the PNGs go (created if needed).
        models_dir: the saved models (``<kind>-<stage>-<model>.npz``).
        datasets_dir: the saved datasets (``<kind>-<stage>.npz``).
        demos_dir: the demonstrations (``<TYPE>/<split>/*.parquet``).

    Returns:
        ``(caption, png path)`` per figure drawn, in the thesis's order. Missing inputs skip a
        figure; a figure that fails is logged and skipped, so this never raises for bad data.
    """
    figs = Path(figs_dir)

    def curves(kind: str, stage: str, draw: Callable[..., str], *args: Any) -> Callable:
        def job(png: Path) -> str | None:
            dataset = _load_dataset(datasets_dir, kind, stage)
            if dataset is None:
                return None
            models = _load_models(models_dir, kind, stage, dataset)
            if not models:
                return None
            return draw(png, models, dataset, *args)

        return job

    jobs: list[tuple[str, Callable[[Path], str | None]]] = [
        ("learn-fig5_2-path-prediction.png",
         curves("predictor", "paths", path_prediction_figure)),
        ("learn-fig5_5-collision.png", curves("collision", "collision", collision_figure)),
        ("learn-fig5_6-distance.png",
         lambda png: distance_histogram(png, demos_dir) if demos_dir is not None else None),
    ]  # fmt: skip
    for stage, (number, *_) in POLICY_FIGURES.items():
        name = f"learn-fig{number.replace('.', '_')}-policy-{stage}.png"
        jobs.append((name, curves("policy", stage, policy_figure, stage)))

    out: list[tuple[str, Path]] = []
    for name, job in jobs:
        png = figs / name
        try:
            caption = job(png)
        except Exception as exc:  # noqa: BLE001 - a figure must never stop the report
            log.warning("figures: %s not drawn: %s: %s", name, type(exc).__name__, exc)
            continue
        if caption is not None:
            out.append((caption, png))
    return out
