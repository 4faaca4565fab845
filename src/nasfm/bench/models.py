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
  thread and with the library's default count; the best is reported with its thread count;
- **training**: milliseconds per gradient step (batch 512, one thread) of the fused numba
  trainer and of torch's loop, on the policy networks (:mod:`nasfm.bench.training`), and their
  ratio.

Without a model folder the models are untrained ones of the thesis's architectures (policy
mlp5 of stage KL, path predictor mlp5, collision detector mlp2) built here on a tiny synthetic
dataset, so the benchmark always runs: the weights do not change the cost. The machine's load
average is reported beside the figures: on a shared machine they are only as good as the quiet
they were measured in.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from ..stages import STAGES
from .common import load_average
from .latency import _frames, step_latency
from .throughput import _torch_threads, batched_throughput
from .timed_models import _fast, controller_models
from .training import training_speed

__all__ = ["bench_models"]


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
        (float32), ``training_ms_per_step`` (per network: fused, torch, ratio), details
        (``single_step``, ``batched``), the models, the machine and its
        load average before and after.
    """
    say = progress or (lambda msg: None)
    load_before = load_average()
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
    say("training steps, fused and torch")
    training = training_speed(models.policy.stage if stage is not None else "KL", seed=seed)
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
        "training_ms_per_step": training,
        "models": models.describe(),
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "torch_threads_default": torch.get_num_threads(),
        },
        "load_before": load_before,
        "load_after": load_average(),
    }
