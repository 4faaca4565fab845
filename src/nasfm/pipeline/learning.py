"""The pipeline's learning stages: record jobs, then datasets and models, each cached.

``train_stage`` builds one dataset and trains every model of a kind on it; ``dagger_stage``
runs DAgger for a stage's 3-layer policy. Both store their models under ``OUT/models/`` as
``<kind>-<stage>-<model>.npz`` and are reused while their files are intact
(:func:`.cache.cached_files`). The learning stack (torch, scikit-learn) comes with the
``learn`` extra, which every pipeline stage needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..episodes.record import RecordJob
from ..learn.dagger import dagger
from ..learn.datasets import load_dataset, save_dataset
from ..learn.models import model_filename, save_model
from ..learn.modelset import load_path_predictor
from ..learn.train import train_all
from ..perception.predictor import ConstantVelocityPredictor
from ..world.generate import generate
from ..world.splits import SPLITS
from .cache import cached_files
from .settings import PARTS, ReproduceSettings

__all__ = [
    "Place",
    "dagger_environments",
    "dagger_stage",
    "episode_files",
    "record_jobs",
    "train_stage",
]


def record_jobs(settings: ReproduceSettings, demos: Path) -> list[Any]:
    """Record jobs: every split of every type (quick: the first few of each split)."""
    types = ("A", "B", "D", "K", "L", "Lab", "Paths", "Collision")
    jobs = []
    for t in types:
        split = SPLITS[t]
        for part, n in zip(PARTS, settings.per_split, strict=True):
            lo, hi = getattr(split, part)
            if hi <= lo:
                continue
            count = hi - lo
            if settings.quick:
                count = min(count, n * (6 if t == "Collision" else 1))
            jobs.append(RecordJob(t, count, settings.seed, demos / t / part, start=lo))
    return jobs


def episode_files(demos: Path, types: tuple[str, ...]) -> list[Path]:
    files: list[Path] = []
    for t in types:
        files += sorted((demos / t).glob("*/*.parquet"))
    return files


@dataclass(frozen=True)
class Place:
    """Where a run's learning stages read and write, and how they log.

    Attributes:
        settings: the run's settings.
        cache: the stage cache folder (``OUT/cache``; datasets go beside it).
        models: the model folder (``OUT/models``).
        log: one line per event.
    """

    settings: ReproduceSettings
    cache: Path
    models: Path
    log: Callable[[str], None]


def train_stage(
    at: Place, kind: str, stage: str, dataset_fn: Callable[[], Any], key: Any
) -> dict[str, Any]:
    """Build a dataset and train every model of a kind on it (cached)."""
    settings, cache, models_dir = at.settings, at.cache, at.models

    def compute() -> dict[str, Any]:
        t0 = time.perf_counter()
        dataset = dataset_fn()
        save_dataset(dataset, cache.parent / "datasets" / f"{kind}-{stage}.npz")
        built = time.perf_counter() - t0
        result = train_all(kind, dataset, epochs=settings.train_epochs, seed=settings.seed)
        files = {}
        for name, model in result.models.items():
            path = save_model(model, models_dir / model_filename(kind, stage, name))
            files[name] = str(path)
        seconds = {
            name: float(m.metadata.get("training", {}).get("wall_time_s", float("nan")))
            for name, m in result.models.items()
        }
        return {
            "metrics": result.metrics,
            "files": files,
            "samples": dataset.counts(),
            "dataset_seconds": built,
            "train_seconds": seconds,
        }

    out, hit = cached_files(
        cache, f"train-{kind}-{stage}", key, compute, lambda o: o["files"].values()
    )
    at.log(f"{kind} {stage}: {len(out['files'])} models ({'cached' if hit else 'trained'})")
    return out


def dagger_environments(train_envs: list[tuple[str, int]], seed: int) -> Callable[[int], list[Any]]:
    """The environments DAgger's iteration ``i`` flies: the stage's train environments first,
    then as many fresh ones of each type per iteration, numbered past the type's thesis sets
    (:data:`~nasfm.world.splits.SPLITS` ``count``), so none is a validation or test one."""
    per: dict[str, int] = {}
    for t, _ in train_envs:
        per[t] = per.get(t, 0) + 1

    def envs(i: int) -> list[Any]:
        if i == 1:
            return [generate(t, k, seed) for t, k in train_envs]
        first = {t: SPLITS[t].count + (i - 2) * n for t, n in per.items()}
        return [generate(t, first[t] + j, seed) for t, n in per.items() for j in range(n)]

    return envs


def dagger_stage(at: Place, stage: str, pred_path: str | None, key: Any) -> dict[str, Any]:
    """DAgger for the 3-layer policy of a stage on its train environments (cached)."""
    settings, cache, models_dir, log = at.settings, at.cache, at.models, at.log

    def compute() -> dict[str, Any]:
        base = load_dataset(cache.parent / "datasets" / f"policy-{stage}.npz")
        train_envs = sorted({(s.env_type, s.index) for s in base.sources if s.split == "train"})
        specs = dagger_environments(train_envs, settings.seed)

        def predictor() -> Any:
            if pred_path is None:
                return ConstantVelocityPredictor()
            return load_path_predictor(pred_path, numpy=False)

        def train(data: Any, previous: Any) -> Any:
            epochs = settings.train_epochs if previous is None else settings.dagger_epochs
            init = None if previous is None else {"mlp3": previous}
            result = train_all("policy", data, epochs=epochs, seed=settings.seed,
                               models=["mlp3"], init=init)  # fmt: skip
            return result.models["mlp3"]

        t0 = time.perf_counter()
        policy, data, history = dagger(
            base, specs, train, predictor, settings.dagger_iterations, log=log,
            noise=settings.dart, seed=settings.seed,
        )  # fmt: skip
        name = settings.dagger_variant
        path = save_model(policy, models_dir / model_filename("policy", stage, name))
        return {"file": str(path), "history": history, "metrics": policy.metadata["metrics"],
                "samples": data.counts(), "seconds": time.perf_counter() - t0}  # fmt: skip

    out, hit = cached_files(cache, f"dagger-{stage}", key, compute, lambda o: [o["file"]])
    log(f"dagger {stage}: {len(out['history'])} iterations ({'cached' if hit else 'flown'})")
    return out
