"""Recording one chunk of episodes in a worker process; file names and defaults."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ...control import make_controller
from ...sim.conditions import IDEAL, Conditions
from ...sim.rollout import rollout
from ...world.generate import env_name, generate
from ..executor import report_progress
from ..store import episode_summary, save_episode

DEFAULT_CONTROLLERS: dict[str, str] = {"Collision": "straight", "Paths": "follow"}
FALLBACK_CONTROLLER = "expert"
MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
#: Environments per batched rollout (and per worker task) unless the caller says otherwise.
DEFAULT_CHUNK = 16
#: Episodes' worth of steps between two progress reports of a chunk.
PROGRESS_STEP = 0.02


def default_controller(env_type: str) -> str:
    """The controller that records a type's demonstrations by default (module docstring)."""
    return DEFAULT_CONTROLLERS.get(env_type, FALLBACK_CONTROLLER)


def episode_path(out_dir: str | os.PathLike[str], env_type: str, index: int) -> Path:
    """``<out_dir>/<TYPE>-<iiii>.parquet``: where a job writes an episode."""
    return Path(out_dir) / f"{env_name(env_type, index)}.parquet"


# ----------------------------------------------------------------------------- worker side


class ChunkTask(NamedTuple):
    """What a worker needs to record one chunk: plain, picklable data only."""

    env_type: str
    indices: tuple[int, ...]
    seed: int
    controller: str
    out_dir: str
    conditions: dict[str, Any] | None = None  # JSON data of a Conditions; None: ideal


def _plain(value: Any) -> Any:
    """A JSON-safe copy of a summary value: NaN and infinities become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _summary(ep, index: int, path: Path, batch: Sequence[int] | None) -> dict[str, Any]:
    """A manifest entry: index, file, the indices flown in the same rollout, the figures."""
    figures = {k: _plain(v) for k, v in episode_summary(ep).items()}
    batch = None if batch is None else [int(i) for i in batch]
    return {"index": int(index), "file": path.name, "batch": batch, **figures}


def record_chunk(task: ChunkTask) -> dict[str, Any]:
    """Record the episodes of one chunk (a worker function: top level, plain data in and out).

    Regenerates the environments, flies them in one batched rollout with a fresh
    controller, saves each episode atomically and returns
    ``{"env_type", "out_dir", "seconds", "episodes": [summary, ...]}`` where
    ``seconds`` is the wall time of this chunk in its worker.
    """

    t0 = time.perf_counter()
    env_type, indices, seed, controller, out_dir, cond = task
    conditions = IDEAL if cond is None else Conditions.model_validate(cond)
    specs = [generate(env_type, i, seed) for i in indices]
    told = [0.0]

    def on_step(_steps: int, world) -> None:
        # the progress bar's episodes, a share of each flown so far: it moves from the first
        # steps, not only when a whole batch of long episodes ends together
        share = np.where(world.done, 1.0, world.step / np.maximum(world.max_steps, 1))
        flown = float(share.sum())
        if flown - told[0] >= PROGRESS_STEP or int(flown) > int(told[0]):
            report_progress(flown - told[0])
            told[0] = flown

    episodes = rollout(
        specs, make_controller(controller), batch_size=max(1, len(specs)), on_step=on_step,
        conditions=conditions,
    )  # fmt: skip
    rows = []
    for index, ep in zip(indices, episodes, strict=True):
        path = episode_path(out_dir, env_type, index)
        save_episode(ep, path)
        rows.append(_summary(ep, index, path, indices))
    return {
        "env_type": env_type,
        "out_dir": str(out_dir),
        "seconds": time.perf_counter() - t0,
        "episodes": rows,
    }
