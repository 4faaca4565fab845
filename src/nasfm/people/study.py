"""``nasfm people predictors``: every path predictor on held-out real scenes, and the choice.

Top to bottom: load the imported real pieces and split their scenes (train / val / test);
simulated companion paths (recorded ``Paths`` episodes, or a small set flown here); samples of
both; the thesis's predictors (linear, 3- and 5-layer) trained on real, on simulated and on
both, the same format over 1 s (30 increments, ``real-1s``) and the heading predictor on
real; scores per held-out scene; the choice by validation on the real val scenes
(:func:`~nasfm.people.predictors.choose_predictor`, kept as ``chosen_by_val``) and, with
``transfer`` (the default), the controller's choice by the worst scene held out of training
(:mod:`nasfm.people.transfer`: every scene left out in turn, the model shrunk toward constant
velocity). Writes ``predictors.md``, ``predictors.json``, ``chosen.json``, ``transfer.md`` (the
choice on every held-out scene), the trained
thesis-format models (``predictor-<real|sim|both|real-1s>-<model>.npz``) and the chosen one
with its weight (``chosen/predictor-...npz``), each loadable by the learned controller
(``--controller nasfm:DIR,predictor=NAME``; by path:
:func:`nasfm.learn.modelset.load_path_predictor`).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..control import make_controller
from ..episodes.store import load_episode
from ..io_utils import atomic_write_text
from ..learn.models import Model, save_model
from ..learn.train import TrainConfig
from ..perception.predictor import CV_BLEND
from ..sim.rollout import rollout
from ..world.generate import generate
from ..world.splits import split_indices
from .paths import (
    Samples,
    build_samples,
    heading_dataset,
    recording_tracks,
    split_scenes,
    thesis_dataset,
)
from .predictors import (
    CV,
    Choice,
    Predictor,
    choose_predictor,
    constant_velocity,
    score_by_scene,
    train_predictors,
)
from .tracked import tracked_scores, tracked_table
from .tracks import load_people
from .transfer import (
    blend_ratio,
    blend_terms,
    choose_transfer,
    nested_check,
    run_folds,
    transfer_table,
)

__all__ = ["run_study", "simulated_tracks"]

TRACKED_NOTE = (
    "Every recorded walker seen by the on-board camera at 3 m (the detector's defaults: 15 Hz, "
    "0.11 m noise per axis, 7 % of frames missed) and followed by the constant-velocity Kalman "
    "tracker; the predictors read its positions, scored on the true position 1 s ahead. "
    "'ratio': MSE on the tracker's estimate over the same predictor's on the exact recording; "
    "`kalman`: the tracker's own velocity kept for 1 s, over cv on the exact recording."
)


def simulated_tracks(
    sim_dir: str | os.PathLike[str] | None, train: int = 20, val: int = 5, seed: int = 0
) -> list[tuple[str, np.ndarray]]:
    """``("sim-train" | "sim-val", xy)`` companion paths of ``Paths`` environments.

    From the ``Paths-*.parquet`` episodes of ``sim_dir`` (split by environment index, SPEC §3),
    or, without it, the first ``train`` train and ``val`` val environments flown here by the
    ``follow`` controller (the companion's path does not depend on the drone).
    """
    part_of = {i: p for p in ("train", "val", "test") for i in split_indices("Paths", p)}
    if sim_dir is not None:
        files = sorted(Path(sim_dir).glob("Paths-*.parquet"))
        if not files:
            raise FileNotFoundError(f"{sim_dir}: no Paths-*.parquet episodes")
        episodes = [load_episode(f) for f in files]
    else:
        idx = [*split_indices("Paths", "train")[:train], *split_indices("Paths", "val")[:val]]
        episodes = rollout([generate("Paths", i, seed) for i in idx], make_controller("follow"))
    out = []
    for ep in episodes:
        part = part_of.get(int(ep.env.meta.index))
        if part in ("train", "val"):
            out.append((f"sim-{part}", np.asarray(ep.companion_pos, dtype=np.float64)))
    return out


def _table(scores: dict[str, dict[str, dict[str, float]]], title: str) -> list[str]:
    lines = [f"### {title}", "", "| scene | predictor | trained on | MSE m² | ADE m | FDE m | "
             "× cv MSE | samples |", "|---|---|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for scene, rows in scores.items():
        for name, r in rows.items():
            trained = r.get("trained_on", "-")
            lines.append(
                f"| {scene} | {name} | {trained} | {r['mse']:.4f} | {r['ade']:.3f} | "
                f"{r['fde']:.3f} | {r['ratio']:.3f} | {r['samples']} |"
            )
    return [*lines, ""]


def _cross_table(cross: dict[str, Any]) -> list[str]:
    scenes = list(cross)
    names = list(next(iter(cross.values()))["scores"]) if cross else []
    lines = [
        "### Leave one scene out: × cv MSE on each held-out scene",
        "",
        "| predictor | " + " | ".join(scenes) + " |",
        "|---|" + "---:|" * len(scenes),
    ]
    for n in names:
        cells = [f"{cross[s]['scores'][n]['ratio']:.3f}" for s in scenes]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    chosen = [
        f"{cross[s]['chosen']['name']} ({cross[s]['chosen']['test_ratio']:.3f})" for s in scenes
    ]
    lines.append("| **chosen by val** | " + " | ".join(chosen) + " |")
    vals = [cross[s]["val_scene"] for s in scenes]
    lines.append("| val scene | " + " | ".join(vals) + " |")
    return [*lines, ""]


class _Data:
    """The samples of one study: real (all scenes) and simulated (sim-train, sim-val)."""

    def __init__(self, real: Samples, sim: Samples) -> None:
        self.real, self.sim = real, sim

    def of(self, split: dict[str, str], part: str) -> Samples:
        return self.real.take(np.isin(self.real.scene, [s for s, q in split.items() if q == part]))


def _fold(
    data: _Data,
    split: dict[str, str],
    config: TrainConfig,
    sim_models: list[Predictor],
    models: Sequence[str],
) -> list[Predictor]:
    """The predictors trained on one split of the real scenes (sim-only ones are shared)."""
    both = Samples.concat([data.real, data.sim.take(data.sim.scene == "sim-train")])
    datasets = {
        "real": thesis_dataset(data.real, split, "real"),
        "both": thesis_dataset(both, {**split, "sim-train": "train"}, "both"),
        "real-1s": thesis_dataset(data.real, split, "real-1s", window=30),
    }
    heading = heading_dataset(data.real, split)
    trained = train_predictors(datasets, models, config, heading)
    n = len(models)
    return [*trained[:n], *sim_models, *trained[n:]]


def _judge(
    data: _Data, split: dict[str, str], predictors: list[Predictor], margin: float
) -> tuple[list[Predictor], dict[str, Any], Choice]:
    """Scores on the val and test scenes (and sim-val), and the choice by val."""
    cv = constant_velocity()
    references = [constant_velocity(1, name="cv-last"), constant_velocity(30, name="cv-1s")]
    everyone = [cv, *references, *predictors]
    scores = {p: score_by_scene(everyone, data.of(split, p), cv) for p in ("val", "test")}
    scores["sim-val"] = score_by_scene(everyone, data.sim.take(data.sim.scene == "sim-val"), cv)
    for table in scores.values():
        for rows in table.values():
            for p in everyone:
                rows[p.name]["trained_on"] = p.trained_on
    val_all = scores["val"]["all"]
    choice = choose_predictor(
        {p.name: val_all[p.name]["mse"] for p in predictors},
        val_all[CV]["mse"],
        {p.name: p.controller_ready for p in predictors},
        margin,
        [s for s, q in split.items() if q == "val"],
    )
    return everyone, scores, choice


def run_study(
    people: str | os.PathLike[str],
    out: str | os.PathLike[str],
    sim_dir: str | os.PathLike[str] | None = None,
    val_scenes: Sequence[str] | None = None,
    test_scenes: Sequence[str] | None = None,
    epochs: int = 30,
    stride: int = 3,
    sim_count: tuple[int, int] = (20, 5),
    seed: int = 0,
    margin: float = 1.0,
    cross: bool = False,
    models: Sequence[str] = ("linear", "mlp3", "mlp5"),
    log: Any = None,
    transfer: bool = True,
    tracked: bool = True,
    fold_cache: Callable[[str, Callable[[], Any]], Any] | None = None,
) -> dict[str, Any]:
    """Train, score and choose (see the module notes); returns the JSON document written.

    With ``cross``, also every leave-one-scene-out fold: each scene held out in turn, the
    next one (in sorted order) for validation, the rest for training. With ``transfer``,
    the controller's predictor is chosen by the worst held-out scene of such folds (fewer
    predictors: the thesis format on real; ``fold_cache(scene, compute)`` may cache each).
    With ``tracked``, cv and the chosen predictor also read the tracker's estimate of every
    walker seen by the on-board camera (:mod:`nasfm.people.tracked`).
    """
    say = log or (lambda _m: None)
    t0 = time.perf_counter()
    out = Path(out)
    recordings = load_people(people)
    split = split_scenes([r.scene for r in recordings], val_scenes, test_scenes, seed)
    data = _Data(
        build_samples(recording_tracks(recordings), stride=stride),
        build_samples(simulated_tracks(sim_dir, *sim_count, seed=seed), stride=stride),
    )
    say(f"{data.real.count} real samples ({split}), {data.sim.count} simulated")
    config = TrainConfig(epochs=epochs, early_stopping=True, patience=5, seed=seed, threads=1)
    sim_ds = thesis_dataset(data.sim, {"sim-train": "train", "sim-val": "val"}, "sim")
    sim_models = train_predictors({"sim": sim_ds}, models, config)
    predictors = _fold(data, split, config, sim_models, models)
    say(f"trained {len(predictors)} predictors in {time.perf_counter() - t0:.0f} s")
    everyone, scores, choice = _judge(data, split, predictors, margin)
    chosen_file = None
    for p in predictors:
        if p.controller_ready and p.model is not None:
            path = save_model(p.model, out / f"predictor-{p.trained_on}-{p.model.name}.npz")
            if p.name == choice.name:
                chosen_file = path.name
    doc: dict[str, Any] = {
        "people": str(people),
        "scenes": split,
        "samples": {"real": data.real.count, "sim": data.sim.count, "stride": stride},
        "epochs": epochs,
        "models": list(models),
        "seed": seed,
        "chosen": {
            **choice.to_json(),
            "file": chosen_file,
            "controller": "predictor=cv" if choice.name == CV else f"predictor={chosen_file}",
            "test_ratio": scores["test"]["all"][choice.name]["ratio"],
        },
        "scores": scores,
    }
    if transfer:
        terms = run_folds(data.real, sorted(split), config, models, sim_models, fold_cache)
        doc["transfer"], used = _transfer(terms, data.of(split, "test"), predictors, margin, out)
        doc["chosen_by_val"], doc["chosen"] = doc["chosen"], doc["transfer"]["chosen"]
        atomic_write_text(out / "transfer.md", "\n".join(transfer_table(doc["transfer"])))
        say(f"transfer: {doc['chosen']['reason']}")
    md_tracked: list[str] = []
    if tracked:
        seen = [constant_velocity(), constant_velocity(30, name="cv-1s"), *([used] if transfer
                else [p for p in predictors if p.name == doc["chosen"]["name"]])]  # fmt: skip
        doc["tracked"] = tracked_scores(recording_tracks(recordings), seen, stride)
        md_tracked = tracked_table(doc["tracked"], TRACKED_NOTE)
        ratios = ", ".join(f"{n} {r['ratio']:.2f}" for n, r in doc["tracked"]["all"].items())
        say(f"tracked / exact MSE: {ratios}")
    md_cross: list[str] = []
    if cross:
        doc["cross"] = _cross(data, split, config, sim_models, models, margin, say)
        md_cross = _cross_table(doc["cross"])
    doc["wall_s"] = time.perf_counter() - t0
    atomic_write_text(out / "predictors.json", json.dumps(doc, indent=1))
    atomic_write_text(out / "chosen.json", json.dumps(doc["chosen"], indent=1))
    md = [
        "## Path predictor on real walkers (beyond the thesis)",
        "",
        f"Data: `{people}`; scenes {json.dumps(split)}. MSE per axis of the 1-s displacement; "
        "ADE/FDE in metres; × cv = MSE over constant velocity's (velocity of the last 10 ticks).",
        "",
        f"**Chosen for the learned controller: {doc['chosen']['name']}** — "
        f"{doc['chosen']['reason']}{' (every held-out scene: `transfer.md`)' * transfer}. "
        f"On the held-out test scenes it has {doc['chosen']['test_ratio']:.3f} × cv's MSE.",
        "",
        *_table(scores["test"], "Held-out test scenes"),
        *_table(scores["val"], "Validation scenes (selection)"),
        *_table({"sim-val": scores["sim-val"]["all"]}, "Simulated validation paths"),
        *md_tracked,
        *md_cross,
    ]
    atomic_write_text(out / "predictors.md", "\n".join(md))
    return doc


def _cross(
    data: _Data,
    split: dict[str, str],
    config: TrainConfig,
    sim_models: list[Predictor],
    models: Sequence[str],
    margin: float,
    say: Any,
) -> dict[str, Any]:
    """Leave one scene out: per held-out scene, every predictor's scores and the choice."""
    scenes = sorted(split)
    out: dict[str, Any] = {}
    for k, scene in enumerate(scenes):  # one fold per scene (a handful), batched inside
        val = scenes[(k + 1) % len(scenes)]
        fold = split_scenes(scenes, val=[val], test=[scene])
        _, scores, choice = _judge(
            data, fold, _fold(data, fold, config, sim_models, models), margin
        )
        out[scene] = {
            "val_scene": val,
            "chosen": {
                **choice.to_json(),
                "test_ratio": scores["test"]["all"][choice.name]["ratio"],
            },
            "scores": scores["test"]["all"],
        }
        say(f"fold {scene}: chose {choice.name}, {out[scene]['chosen']['test_ratio']:.3f} x cv")
    return out


def _transfer(
    terms: dict[str, Any], test: Samples, predictors: list[Predictor], margin: float, out: Path
) -> tuple[dict[str, Any], Predictor]:
    """The worst-scene choice over the folds' terms, its model file and its test-scene ratio,
    and the chosen predictor.

    The file is the main split's model of the chosen name with its weight in the metadata
    (``cv_blend``, read by :class:`nasfm.perception.predictor.PathModel`).
    """
    by_name = {p.name: p for p in predictors}
    ready = {n: n in by_name and by_name[n].controller_ready for by in terms.values() for n in by}
    choice = choose_transfer(terms, ready, margin)
    chosen: dict[str, Any] = {**choice.to_json(), "rule": "worst held-out scene", "file": None,
                              "controller": "predictor=cv", "test_ratio": 1.0}  # fmt: skip
    p = by_name.get(choice.name)
    if p is not None and p.model is not None:
        meta = {**p.model.metadata, CV_BLEND: {"weight": choice.weight, "window": 10}}
        blended = Model(meta, p.model.standardisation, p.model.weights, p.model.module)
        (out / "chosen").mkdir(parents=True, exist_ok=True)
        path = save_model(blended, out / "chosen" / f"predictor-{p.trained_on}-{p.model.name}")
        chosen["file"] = str(path.relative_to(out))
        chosen["controller"] = f"predictor={path.name}"
        t = blend_terms(p.predict(test), constant_velocity().predict(test), test)
        chosen["test_ratio"] = blend_ratio(t, choice.weight)
    doc = {"choice": choice.to_json(), "chosen": chosen, "folds": terms,
           "nested": nested_check(terms, ready, margin)}  # fmt: skip
    if p is None:
        return doc, constant_velocity(name=CV)
    cv, w = constant_velocity(), choice.weight

    def predict(s: Samples) -> np.ndarray:
        return w * p.predict(s) + (1.0 - w) * cv.predict(s)

    return doc, Predictor(f"{w:.2f} x {p.name} + cv", predict, p.trained_on)
