"""Tiny trained models for the deployment tests: synthetic datasets, a few epochs, seconds.

The policy learns a follow law ``a = 1.5 (f_g + o) - 2 v`` (o: 1.2 m to the right of and 0.8 m
above the companion's predicted centre), the predictor constant velocity (``3 * sum`` of the
last 10 increments), the detector ``|F_o| > 2 and approaching``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nasfm.learn.datasets import COLLISION_FEATURES, POLICY_TARGETS, Dataset, Standardisation
from nasfm.learn.models import save_model
from nasfm.learn.train import TrainConfig, fit
from nasfm.perception.features import LAYOUTS

OFFSET = np.array([0.0, -1.2, 0.8])


def _dataset(kind, stage, layout, names, targets, X, Y, info=None) -> Dataset:
    n = X.shape[0]
    split = np.repeat(np.arange(3, dtype=np.int8), [n - 2 * (n // 6), n // 6, n // 6])
    return Dataset(kind, stage, layout, tuple(names), tuple(targets), X, Y, split,
                   np.zeros(n, dtype=np.int32), Standardisation.fit(X, Y), (),
                   info=info or {})  # fmt: skip


def datasets(n: int = 3000, seed: int = 0) -> dict[str, Dataset]:
    rng = np.random.default_rng(seed)
    X = np.concatenate(
        [rng.normal(0, 2, (n, 6)), rng.normal(0, 0.3, (n, 6)), rng.normal(0, 1, (n, 3))], axis=1
    )
    Y = np.clip(1.5 * (X[:, 3:6] + OFFSET) - 2.0 * X[:, 12:15], -3, 3)
    policy = _dataset("policy", "KL", "full", LAYOUTS["full"], POLICY_TARGETS, X, Y)
    inc = rng.normal(0.0, 0.03, (n, 1)) + rng.normal(0.0, 0.003, (n, 10))
    names = [f"d{i}" for i in range(10)]
    path = _dataset("predictor", "paths", "increments", names, ["disp"], inc,
                    3.0 * inc.sum(axis=1, keepdims=True),
                    {"window": 10, "horizon_frames": 30})  # fmt: skip
    Xc = np.concatenate([rng.normal(0, 1.5, (n, 3)), rng.normal(0, 1, (n, 3))], axis=1)
    hit = (np.linalg.norm(Xc[:, :3], axis=1) > 2.0) & (
        np.einsum("ij,ij->i", Xc[:, :3], Xc[:, 3:]) < 0
    )
    col = _dataset("collision", "collision", "collision", COLLISION_FEATURES, ["collision"],
                   Xc, hit[:, None].astype(np.float64))  # fmt: skip
    return {"policy": policy, "predictor": path, "collision": col}


def train(folder: Path, names: dict[str, tuple[str, ...]] | None = None) -> Path:
    """Train and save the models ``names`` (kind -> model names) into ``folder``."""
    names = names or {"policy": ("mlp3",), "predictor": ("mlp3",), "collision": ("mlp2",)}
    config = TrainConfig(epochs=40, lr=5e-3, batch_size=256)
    data = datasets()
    folder.mkdir(parents=True, exist_ok=True)
    for kind, models in names.items():
        for name in models:
            save_model(fit(kind, name, data[kind], config), folder)
    return folder
