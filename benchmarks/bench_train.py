"""Training against the code before, side by side in one run, on one thread:
``python benchmarks/bench_train.py [--before REV] [--samples 100000] [--epochs 3] [--runs 3]``.

``REV``'s package (default: the commit before the kernels' ``error_model="numpy"``, d258fd4)
is extracted with ``git archive`` as ``nasfm_before`` (``bench_crowd``'s way); both train the
same policies (the thesis's 3-layer network and the wide one, each from the same initial
weights) with the fused trainer on the same ``--samples`` random standardised samples, for
``--epochs`` epochs of batch 512, interleaved, best of ``--runs``, each figure the thread's CPU
time per gradient step on ONE numba thread (a DAgger run trains on one worker's core). Prints
ms per step, the ratio, and whether both ended with the same weights, bit for bit. The first
run compiles both.
"""

import argparse
import importlib
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench_crowd import extract_before
from nasfm._threads import limit

BEFORE = "d258fd4"


def _package(name: str):
    parts = ("learn.models.architectures", "learn.fused", "learn.train", "_threads")
    mod = {k: importlib.import_module(f"{name}.{k}") for k in parts}
    mod["_threads"].limit(1)
    return mod


def _train(mod, network: str, x: np.ndarray, y: np.ndarray, epochs: int):
    """Thread CPU seconds per gradient step of training ``network`` on (x, y), and its weights."""
    arch = mod["learn.models.architectures"]
    torch.manual_seed(0)
    module = arch.MLP(x.shape[1], y.shape[1], arch.ARCHITECTURES[("policy", network)])
    config = mod["learn.train"].TrainConfig(epochs=epochs, seed=0, engine="fused")
    cut = len(x) * 4 // 5
    parts = {"train": (x[:cut], y[:cut]), "val": (x[cut:], y[cut:])}
    fused = mod["learn.fused"]
    t0 = time.thread_time()
    fused.fit_fused(module, parts, config, fused.LOSS_MSE)
    took = time.thread_time() - t0
    steps = epochs * -(-cut // config.batch_size)
    weights = np.concatenate([p.detach().numpy().ravel() for p in module.parameters()])
    return took / steps, weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE, help="the git revision to compare with")
    parser.add_argument("--samples", type=int, default=100_000, help="samples (4/5 trained on)")
    parser.add_argument("--epochs", type=int, default=3, help="epochs per run")
    parser.add_argument("--runs", type=int, default=3, help="runs of each, best taken")
    args = parser.parse_args()
    limit(1)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((args.samples, 13)).astype(np.float32)
    y = rng.standard_normal((args.samples, 3)).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        extract_before(args.before, Path(tmp))
        mods = {k: _package(k) for k in ("nasfm_before", "nasfm")}
        print(f"one thread, CPU ms per gradient step (batch 512); before = {args.before}")
        for network in ("mlp3", "mlp3-wide"):
            best, weights = {}, {}
            for mod in mods.values():
                _train(mod, network, x[:2048], y[:2048], 1)  # compile
            for _ in range(args.runs):
                for k, mod in mods.items():
                    per, weights[k] = _train(mod, network, x, y, args.epochs)
                    best[k] = min(best.get(k, np.inf), per * 1e3)
            same = np.array_equal(weights["nasfm_before"], weights["nasfm"])
            print(f"  {network:10s} before {best['nasfm_before']:.3f}  now {best['nasfm']:.3f}  "
                  f"before/now {best['nasfm_before'] / best['nasfm']:.2f}x  "
                  f"same weights: {same}")  # fmt: skip


if __name__ == "__main__":
    main()
