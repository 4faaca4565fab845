"""Speed of the learned controller's models (``nasfm bench models``; SPEC §5-§7, §9).

Two figures, measured in this process and reported, never asserted:

- **single step, one drone** (B = 1): the median wall time of
  :meth:`NASFMController.act <nasfm.control.nasfm.NASFMController.act>`, which runs the path
  predictor, the feature vector, the policy and the collision detector, over ``calls``
  consecutive frames of a closed-loop flight; once with the models in torch (as loaded) and
  once through :class:`~nasfm.learn.fastmlp.FastModel` (numpy, float64). Torch is held to one
  thread here (one drone, one core). The same frames feed both, and each stage is also timed
  alone (``components_us``);
- **batched inference**: samples per second of the policy MLP on ``batch`` (65,536) samples:
  the torch module alone (float32, inference mode, inputs already standardised), the whole
  :meth:`Model.predict <nasfm.learn.models.Model.predict>` (float64 in and out, standardisation
  and casts included), and the numpy path in float32 and float64. Each is measured with one
  thread and with the library's default count; the best is reported with its thread count.

Without a model folder the models are untrained ones of the thesis's architectures (policy
mlp5 of stage KL, path predictor mlp5, collision detector mlp2) built here on a tiny synthetic
dataset, so the benchmark always runs: the weights do not change the cost. The machine's load
average is reported beside the figures: on a shared machine they are only as good as the quiet
they were measured in.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..control.nasfm import NASFMController
from ..learn.datasets import (
    COLLISION_FEATURES,
    POLICY_TARGETS,
    Dataset,
    Kind,
    Standardisation,
    path_feature_names,
)
from ..learn.fastmlp import FastModel
from ..learn.models import MODELS, Model, load_model, make_model, model_filename
from ..perception.collision import CollisionDetector
from ..perception.features import LAYOUTS, feature_vector, obstacle_force
from ..perception.predictor import LearnedPathPredictor, PathModel
from ..sim.engine import step
from ..sim.state import WorldBatch, from_specs
from ..stages import STAGES
from ..world.generate import generate

__all__ = ["ControllerModels", "batched_throughput", "bench_models", "controller_models",
           "step_latency", "synthetic_models"]  # fmt: skip

#: Policy stages in order of preference when a folder holds several (KL: 15 inputs, obstacles).
STAGE_PREFERENCE = ("KL", "Lab", "AB", "D")
#: Models of each kind in order of preference (the thesis's run-time choices first).
MODEL_PREFERENCE = {
    Kind.POLICY: ("mlp5", "mlp3", "linear", "naive"),
    Kind.PREDICTOR: ("mlp5", "mlp3", "linear", "naive"),
    Kind.COLLISION: ("mlp2", "mlp3", "logistic", "naive"),
}


@dataclasses.dataclass(frozen=True)
class ControllerModels:
    """The three models of the learned controller (predictor and detector may be absent)."""

    policy: Model
    predictor: Model | None
    collision: Model | None
    source: str  # the folder, or "untrained (in-process)"

    def describe(self) -> dict[str, Any]:
        def stem(m: Model | None) -> str | None:
            return None if m is None else m.stem

        params = {
            k: (None if m is None else m.parameter_count())
            for k, m in (("policy", self.policy), ("predictor", self.predictor),
                         ("collision", self.collision))
        }  # fmt: skip
        return {
            "source": self.source,
            "policy": stem(self.policy),
            "predictor": stem(self.predictor),
            "collision": stem(self.collision),
            "parameters": params,
        }


# ----------------------------------------------------------------------------- the models


def _synthetic_dataset(kind: Kind, stage: str, rng: np.random.Generator) -> Dataset:
    """A tiny random dataset (train split only) with the layout of ``kind`` / ``stage``."""
    if kind is Kind.POLICY:
        layout = STAGES[stage].layout
        features, targets = tuple(LAYOUTS[layout]), POLICY_TARGETS
    elif kind is Kind.PREDICTOR:
        layout, features, targets = "increments", path_feature_names(10), ("disp_30",)
    else:
        layout, features, targets = "collision", COLLISION_FEATURES, ("collision",)
    n = 64
    X = rng.normal(size=(n, len(features)))
    Y = rng.normal(size=(n, len(targets)))
    if kind is Kind.COLLISION:
        Y = (Y > 0).astype(np.float64)
    return Dataset(
        kind=kind,
        stage=stage,
        layout=layout,
        feature_names=features,
        target_names=targets,
        X=X,
        Y=Y,
        split=np.zeros(n, dtype=np.int8),
        source=np.zeros(n, dtype=np.int32),
        standardisation=Standardisation.fit(X, Y, standardise_y=kind is not Kind.COLLISION),
        sources=(),
        info={"synthetic": True},
    )


def synthetic_models(stage: str = "KL", seed: int = 0) -> ControllerModels:
    """Untrained models of the run-time architectures: policy mlp5, predictor mlp5, mlp2."""
    rng = np.random.default_rng(seed)
    return ControllerModels(
        policy=make_model(Kind.POLICY, "mlp5", _synthetic_dataset(Kind.POLICY, stage, rng), seed),
        predictor=make_model(
            Kind.PREDICTOR, "mlp5", _synthetic_dataset(Kind.PREDICTOR, "paths", rng), seed
        ),
        collision=make_model(
            Kind.COLLISION, "mlp2", _synthetic_dataset(Kind.COLLISION, "collision", rng), seed
        ),
        source="untrained (in-process)",
    )


def _pick(folder: Path, kind: Kind, stages: tuple[str, ...]) -> Model | None:
    for stage in stages:
        for name in MODEL_PREFERENCE[kind]:
            path = folder / model_filename(kind, stage, name)
            if path.is_file():
                return load_model(path)
    return None


def controller_models(models_dir: str | os.PathLike[str] | None = None) -> ControllerModels:
    """The models to time: from a folder of saved models, or untrained ones.

    From a folder: the policy of the first stage of :data:`STAGE_PREFERENCE` that has one
    (mlp5, else mlp3, linear, naive), the path predictor (mlp5 first) and the collision
    detector (mlp2 first); a missing predictor or detector is left out of the step.

    Raises:
        FileNotFoundError: no such folder. ValueError: no policy model in it.
    """
    if models_dir is None:
        return synthetic_models()
    folder = Path(models_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such model folder")
    policy = _pick(folder, Kind.POLICY, STAGE_PREFERENCE)
    if policy is None:
        names = ", ".join(MODELS[Kind.POLICY])
        raise ValueError(f"{folder}: no policy model (policy-<stage>-<{names}>.npz)")
    return ControllerModels(
        policy=policy,
        predictor=_pick(folder, Kind.PREDICTOR, ("paths",)),
        collision=_pick(folder, Kind.COLLISION, ("collision",)),
        source=str(folder),
    )


# ----------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    prev = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


@contextlib.contextmanager
def _blas_threads(n: int | None) -> Iterator[None]:
    """Limit numpy's BLAS threads (threadpoolctl ships with scikit-learn; skipped if absent)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - scikit-learn depends on it
        yield
        return
    with threadpool_limits(limits=n):
        yield


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _fast(models: ControllerModels) -> ControllerModels:
    def wrap(m: Model | None) -> Any:
        return None if m is None else FastModel(m)

    return ControllerModels(
        wrap(models.policy), wrap(models.predictor), wrap(models.collision), models.source
    )


def _controller(models: ControllerModels) -> NASFMController:
    predictor = None
    if models.predictor is not None:
        predictor = LearnedPathPredictor(PathModel(models.predictor))  # type: ignore[arg-type]
    detector = None if models.collision is None else CollisionDetector(models.collision)
    return NASFMController(models.policy, predictor, detector)


def _frames(models: ControllerModels, env_type: str, n: int, seed: int) -> list[WorldBatch]:
    """``n`` consecutive worlds (B = 1) of a closed-loop flight; restarts when it ends."""
    start = from_specs([generate(env_type, 0, seed)])
    ctrl = _controller(_fast(models))
    ctrl.reset(start)
    world, out = start, []
    for _ in range(n):
        out.append(world)
        world = step(world, ctrl.act(world))
        if world.done.all():
            world = start
    return out


def _median_us(samples: list[float]) -> float:
    return 1e6 * statistics.median(samples)


# ----------------------------------------------------------------------------- single step


def step_latency(
    models: ControllerModels, frames: list[WorldBatch], warmup: int = 50
) -> dict[str, Any]:
    """Median time of one controller step for one drone, and of each stage of it.

    Args:
        models: the controller's models (torch :class:`Model` or :class:`FastModel`).
        frames: consecutive worlds (B = 1) to act on, in order.
        warmup: calls before timing starts (caches, numba dispatch).

    Returns:
        ``step_us`` (median of ``act``), ``step_p90_us``, ``components_us`` (``predictor``,
        ``features``, ``policy``, ``collision`` (F_o + detector)), ``calls``.
    """
    ctrl = _controller(models)
    ctrl.reset(frames[0])
    for world in frames[: min(warmup, len(frames))]:
        ctrl.act(world)
    ctrl.reset(frames[0])
    total: list[float] = []
    clock = time.perf_counter
    for world in frames:
        t0 = clock()
        ctrl.act(world)
        total.append(clock() - t0)

    parts: dict[str, list[float]] = {"predictor": [], "features": [], "policy": [],
                                     "collision": []}  # fmt: skip
    ctrl.reset(frames[0])
    layout, params = models.policy.layout, ctrl.features
    for world in frames:
        t0 = clock()
        predicted = ctrl.predictor.predict(world)
        t1 = clock()
        x = feature_vector(world, predicted, layout, params)
        t2 = clock()
        models.policy.predict(x)
        t3 = clock()
        if models.collision is not None:
            f_o = obstacle_force(world, params)
            models.collision.predict_proba(np.concatenate([f_o, world.drone_vel], axis=1))
        t4 = clock()
        for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            parts[name].append(dt)
    return {
        "step_us": _median_us(total),
        "step_p90_us": 1e6 * float(np.quantile(total, 0.9)),
        "components_us": {k: _median_us(v) for k, v in parts.items()},
        "calls": len(frames),
    }


# ----------------------------------------------------------------------------- batched


def _rate(fn: Callable[[], Any], samples: int, repeat: int) -> float:
    """Samples per second of ``fn`` (best of ``repeat`` after one warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return samples / best


def batched_throughput(
    policy: Model, batch: int = 65_536, repeat: int = 5, seed: int = 0
) -> dict[str, Any]:
    """Samples per second of the policy on large batches, per path (see the module notes).

    Returns:
        ``{path: {"samples_per_s", "threads", "by_threads"}}`` for the paths ``torch_module``
        (absent for a model without a torch module), ``model_predict``, ``numpy32``,
        ``numpy64``.
    """
    rng = np.random.default_rng(seed)
    std = policy.standardisation
    X = std.x_mean + std.x_std * rng.normal(size=(batch, len(policy.feature_names)))
    fast64, fast32 = FastModel(policy), FastModel(policy, np.float32)
    X32 = X.astype(np.float32)
    paths: dict[str, tuple[Callable[[], Any], Callable[[int | None], Any]]] = {}
    if policy.module is not None:
        module = policy.module.eval()
        xs = torch.from_numpy(std.x(X).astype(np.float32))

        def torch_module() -> Any:
            with torch.inference_mode():
                return module(xs)

        paths["torch_module"] = (torch_module, _torch_threads)
    paths["model_predict"] = (lambda: policy.predict(X), _torch_threads)
    paths["numpy32"] = (lambda: fast32.predict(X32), _blas_threads)
    paths["numpy64"] = (lambda: fast64.predict(X), _blas_threads)
    out: dict[str, Any] = {}
    default = torch.get_num_threads()
    for name, (fn, limit) in paths.items():
        by: dict[str, float] = {}
        for threads in sorted({1, default}):
            with limit(threads):
                by[str(threads)] = _rate(fn, batch, repeat)
        best = max(by, key=by.__getitem__)
        out[name] = {"samples_per_s": by[best], "threads": int(best), "by_threads": by}
    return out


# ----------------------------------------------------------------------------- all of it


def bench_models(
    models_dir: str | os.PathLike[str] | None = None,
    calls: int = 2000,
    batch: int = 65_536,
    repeat: int = 5,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure the learned controller's models (see the module notes).

    Args:
        models_dir: a folder of saved models (``<kind>-<stage>-<model>.npz``); default:
            untrained models built here.
        calls: controller steps timed (consecutive frames of one flight).
        batch: samples per batched call.
        repeat: batched calls per measurement (the best counts).
        seed: of the environment flown and the synthetic data.
        progress: called with a line before each measurement.

    Returns:
        ``controller_step_us`` (numpy path, median), ``controller_step_us_torch``,
        ``batched_samples_per_s`` (the torch policy module; the numpy float32 path for a model
        without one), ``batched_samples_per_s_model_predict``, ``batched_samples_per_s_numpy``
        (float32), details (``single_step``, ``batched``), the models, the machine and its
        load average before and after.
    """
    say = progress or (lambda msg: None)
    load_before = _load()
    models = controller_models(models_dir)
    stage = STAGES.get(models.policy.stage)
    env_type = stage.bench_type if stage is not None else "L"
    say(f"flying {calls} frames of {env_type}-0000 (B = 1)")
    frames = _frames(models, env_type, calls, seed)
    with _torch_threads(1):
        say("single step, torch models")
        torch_step = step_latency(models, frames)
        say("single step, numpy models")
        numpy_step = step_latency(_fast(models), frames)
    say(f"batched policy inference, {batch} samples")
    batched = batched_throughput(models.policy, batch, repeat, seed)
    headline = batched.get("torch_module", batched["numpy32"])
    return {
        "controller_step_us": numpy_step["step_us"],
        "controller_step_us_torch": torch_step["step_us"],
        "batched_samples_per_s": headline["samples_per_s"],
        "batched_samples_per_s_model_predict": batched["model_predict"]["samples_per_s"],
        "batched_samples_per_s_numpy": batched["numpy32"]["samples_per_s"],
        "single_step": {
            "numpy": numpy_step,
            "torch": torch_step,
            "env": f"{env_type}-0000",
            "torch_threads": 1,
        },
        "batched": {"batch": batch, "repeat": repeat, "paths": batched},
        "models": models.describe(),
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "torch_threads_default": torch.get_num_threads(),
        },
        "load_before": load_before,
        "load_after": _load(),
    }
