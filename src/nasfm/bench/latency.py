"""One controller step for one drone: the median time of ``act``, and of each of its stages."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from ..control.nasfm import NASFMController
from ..perception.collision import CollisionDetector
from ..perception.features import feature_vector, obstacle_force
from ..perception.predictor import LearnedPathPredictor, PathModel
from ..sim.engine import step
from ..sim.state import WorldBatch, from_specs
from ..world.generate import generate
from .timed_models import ControllerModels, _fast

__all__ = ["step_latency"]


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
