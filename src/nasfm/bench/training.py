"""Training speed: gradient steps per second of the fused trainer and of torch's loop.

Both train the same untrained network (a stage's ``mlp3``, ``mlp5`` and ``mlp3-wide``
policies) on the same synthetic dataset, batch 512, one thread, in this process, so their ratio
is the figure to read; the absolute times depend on the machine and its load.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ..learn.datasets import Kind, Standardisation
from ..learn.train import TrainConfig, fit
from .timed_models import _synthetic_dataset

__all__ = ["training_speed"]


def _dataset(stage: str, samples: int, seed: int) -> Any:
    rng = np.random.default_rng(seed)
    base = _synthetic_dataset(Kind.POLICY, stage, rng)
    X = rng.normal(size=(samples, base.X.shape[1]))
    Y = np.tanh(X[:, :3] - X[:, 3:6]) + 0.1 * rng.normal(size=(samples, 3))
    val = samples // 5
    split = np.where(np.arange(samples) < samples - val, 0, 1).astype(np.int8)
    return dataclasses.replace(
        base, X=X, Y=Y, split=split, source=np.zeros(samples, dtype=np.int32),
        standardisation=Standardisation.fit(X[split == 0], Y[split == 0]),
    )  # fmt: skip


def training_speed(
    stage: str = "KL", samples: int = 25_600, epochs: int = 3, seed: int = 0
) -> dict[str, Any]:
    """Milliseconds per gradient step (batch 512) of each engine, per policy network.

    Returns:
        ``{name: {"fused_ms", "torch_ms", "ratio", "steps"}}`` for ``mlp3``, ``mlp5`` and
        ``mlp3-wide``;
        ``ratio`` is torch's time over the fused trainer's. Each figure is the difference of a
        ``1 + epochs`` and a one-epoch training over ``epochs`` epochs of steps, so what every
        fit costs once (building the model, the metrics, compilation) is left out.
    """
    data = _dataset(stage, samples, seed)
    steps = -(-int(np.count_nonzero(data.split == 0)) // 512)
    out: dict[str, Any] = {}
    for name in ("mlp3", "mlp5", "mlp3-wide"):
        ms: dict[str, float] = {}
        for engine in ("fused", "torch"):
            fit("policy", name, data, TrainConfig(epochs=1, seed=seed, engine=engine))  # warm-up
            took = []
            for n in (1, 1 + epochs):
                t0 = time.perf_counter()
                fit("policy", name, data, TrainConfig(epochs=n, seed=seed, engine=engine))
                took.append(time.perf_counter() - t0)
            ms[engine] = 1e3 * (took[1] - took[0]) / (epochs * steps)
        out[name] = {"fused_ms": ms["fused"], "torch_ms": ms["torch"],
                     "ratio": ms["torch"] / ms["fused"], "steps": epochs * steps}  # fmt: skip
    return out
