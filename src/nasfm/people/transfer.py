"""A path predictor that holds on walkers it has not seen: every scene left out, the worst one.

The rule (:func:`choose_transfer`): every scene is held out in turn (:func:`loso_splits`: the
next scene in sorted order stops the training early, the rest train; the held-out scene is
never trained on). On each held-out scene, each learned predictor ``p`` is shrunk toward
constant velocity ``c`` by a weight ``w`` (``w p + (1 - w) c``; ``w = 0`` is constant
velocity, ``w = 1`` the model). Its MSE there is a quadratic in ``w``::

    mse(w) = C + 2 w B + w² A,   A = mean((p - c)²), B = mean((p - c)(c - y)), C = mean((c - y)²)

so a fold keeps only ``A, B, C`` per scene and predictor (:func:`blend_terms`), and every weight
is scored exactly. The choice is the predictor and weight whose **worst** held-out scene has the
lowest ratio ``mse(w) / C``; constant velocity (ratio 1 on every scene) unless that worst ratio
is below ``margin``. So the controller's predictor is never worse than constant velocity on any
held-out scene, and a model that wins on average but loses on one scene is shrunk or dropped.

Why the worst scene and the shrinkage: the val-chosen model won on SDD's own val and test
scenes yet lost to constant velocity on walkers from other recordings; a new place is one more
scene, and the worst of the held-out scenes is the honest bound on it. Choosing the weight on
the same held-out scenes is optimistic, so :func:`nested_check` scores the rule itself out of
sample: for each scene, the rule run on the other scenes' held-out terms, scored on this one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..learn.train import TrainConfig
from .paths import Samples, split_scenes, thesis_dataset
from .predictors import CV, Predictor, constant_velocity, train_predictors

__all__ = [
    "WEIGHTS",
    "TransferChoice",
    "blend_ratio",
    "blend_terms",
    "choose_transfer",
    "fold_terms",
    "loso_splits",
    "nested_check",
    "transfer_table",
]

#: the weights of the model tried (0: constant velocity ... 1: the model alone)
WEIGHTS = tuple(float(w) for w in np.linspace(0.0, 1.0, 21))
#: the training sets of the folds (controller-ready, thesis format) and their input windows
FOLD_DATASETS: dict[str, int | None] = {"real": None, "real-1s": 30}
#: a fold trains on every FOLD_THIN-th sample (neighbours 0.1 s apart say nearly the same; this
#: halves the folds' cost) and scores on every sample of its held-out scene
FOLD_THIN = 2


def loso_splits(scenes: Sequence[str]) -> dict[str, dict[str, str]]:
    """``{held-out scene: split}``: it is ``test``, the next in sorted order ``val``, rest train."""
    names = sorted(set(scenes))
    out = {}
    for k, scene in enumerate(names):
        val = names[(k + 1) % len(names)]
        out[scene] = split_scenes(names, val=[val], test=[scene])
    return out


def blend_terms(pred: np.ndarray, cv: np.ndarray, s: Samples) -> dict[str, float]:
    """``A, B, C`` (m², see the module notes) of predicted displacements (n, 2) on samples."""
    y = s.future[:, -1]
    d, e = pred - cv, cv - y
    return {"A": float(np.mean(d * d)), "B": float(np.mean(d * e)),
            "C": float(np.mean(e * e)), "samples": int(s.count)}  # fmt: skip


def blend_ratio(t: Mapping[str, float], w: float) -> float:
    """MSE of ``w p + (1 - w) c`` over constant velocity's, from :func:`blend_terms`."""
    return (t["C"] + 2.0 * w * t["B"] + w * w * t["A"]) / t["C"] if t["C"] > 0 else 1.0


def fold_terms(
    real: Samples,
    split: Mapping[str, str],
    config: TrainConfig,
    models: Sequence[str],
    shared: Sequence[Predictor] = (),
) -> dict[str, dict[str, float]]:
    """One fold: train on its train scenes, ``{predictor: terms}`` on its test (held-out) scene.

    ``shared``: predictors trained elsewhere on no real scene (the simulated ones), scored too.
    """
    held = real.take(np.isin(real.scene, [s for s, q in split.items() if q == "test"]))
    thin = real.take(np.arange(real.count) % FOLD_THIN == 0)
    datasets = {k: thesis_dataset(thin, split, k, window=w) for k, w in FOLD_DATASETS.items()}
    trained = train_predictors(datasets, models, config)
    cv = constant_velocity().predict(held)
    return {p.name: blend_terms(p.predict(held), cv, held) for p in [*shared, *trained]}


@dataclasses.dataclass(frozen=True)
class TransferChoice:
    """The rule's decision: ``name`` (a predictor or ``"cv"``), its ``weight``, and the scenes.

    ``per_scene``: ``{scene: {"cv_mse", "mse", "ratio"}}`` of the choice on each held-out
    scene; ``worst``: the largest ratio there.
    """

    name: str
    weight: float
    worst: float
    per_scene: dict[str, dict[str, float]]
    reason: str

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _worst(terms: Mapping[str, Mapping[str, Mapping[str, float]]], name: str, w: float) -> float:
    return max(blend_ratio(by[name], w) for by in terms.values())


def choose_transfer(
    terms: Mapping[str, Mapping[str, Mapping[str, float]]],
    ready: Mapping[str, bool] | None = None,
    margin: float = 1.0,
    weights: Sequence[float] = WEIGHTS,
) -> TransferChoice:
    """The predictor and weight of least worst held-out ratio (module notes), else cv.

    Args:
        terms: ``{held-out scene: {predictor: blend_terms}}`` of every fold.
        ready: whether the controller can load each predictor (default: all can).
        margin: the worst ratio must be below it.
        weights: the model's weights tried.
    """
    ready = ready or {}
    scenes = sorted(terms)
    names = sorted(set.intersection(*(set(by) for by in terms.values())) if terms else set())
    names = [n for n in names if ready.get(n, True)]
    best = (1.0, CV, 0.0)
    for n in names:
        for w in weights:
            r = _worst(terms, n, w)
            if r < best[0] - 1e-12:
                best = (r, n, w)
    worst, name, w = best
    if name == CV or worst >= margin:
        name, w, worst = CV, 0.0, 1.0
        reason = (f"no learned predictor, at any weight, beats constant velocity on every one "
                  f"of the {len(scenes)} held-out scenes")  # fmt: skip
    else:
        alone = _worst(terms, name, 1.0)
        reason = (f"{w:.2f} x {name} + {1 - w:.2f} x constant velocity has the least worst "
                  f"held-out ratio over {len(scenes)} scenes, {worst:.3f} "
                  f"({name} alone: {alone:.3f})")  # fmt: skip
    per_scene = {}
    for s in scenes:
        t = terms[s][name] if name != CV else next(iter(terms[s].values()))
        ratio = blend_ratio(t, w)
        per_scene[s] = {"cv_mse": t["C"], "mse": ratio * t["C"], "ratio": ratio,
                        "samples": t["samples"]}  # fmt: skip
    return TransferChoice(name, float(w), float(worst), per_scene, reason)


def nested_check(
    terms: Mapping[str, Mapping[str, Mapping[str, float]]],
    ready: Mapping[str, bool] | None = None,
    margin: float = 1.0,
) -> dict[str, dict[str, Any]]:
    """The rule out of sample: per scene, chosen on the others' terms, its ratio on this one."""
    out = {}
    for s in sorted(terms):
        c = choose_transfer({k: v for k, v in terms.items() if k != s}, ready, margin)
        t = terms[s][c.name] if c.name != CV else {"A": 0.0, "B": 0.0, "C": 1.0}
        out[s] = {"name": c.name, "weight": c.weight, "ratio": blend_ratio(t, c.weight)}
    return out


def run_folds(
    real: Samples,
    scenes: Sequence[str],
    config: TrainConfig,
    models: Sequence[str],
    shared: Sequence[Predictor] = (),
    cached: Callable[[str, Callable[[], Any]], Any] | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """:func:`fold_terms` of every scene held out; ``cached(scene, compute)`` may cache each."""
    out = {}
    for scene, split in loso_splits(scenes).items():  # one fold per scene (a handful)

        def compute(split: dict[str, str] = split) -> dict[str, dict[str, float]]:
            return fold_terms(real, split, config, models, shared)

        out[scene] = cached(scene, compute) if cached is not None else compute()
    return out


def transfer_table(doc: Mapping[str, Any]) -> list[str]:
    """Markdown: the rule's choice on every held-out scene (``doc``: the study's ``transfer``)."""
    c = doc["choice"]
    label = CV if c["name"] == CV else f"{c['weight']:.2f} x {c['name']} + cv"
    lines = [
        "### Leave one scene out, the worst scene: the controller's predictor",
        "",
        f"**{label}** — {c['reason']}.",
        "",
        "| held-out scene | samples | cv MSE m² | chosen MSE m² | × cv | rule chosen without "
        "this scene | its × cv |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    for s, r in c["per_scene"].items():
        n = doc["nested"][s]
        nl = CV if n["name"] == CV else f"{n['weight']:.2f} x {n['name']}"
        lines.append(f"| {s} | {r['samples']} | {r['cv_mse']:.4f} | {r['mse']:.4f} | "
                     f"{r['ratio']:.3f} | {nl} | {n['ratio']:.3f} |")  # fmt: skip
    return [*lines, ""]
