"""Throughput of the vector environment (``nasfm bench vector-env``), measured in this process.

Figures are environment-steps per second of :class:`nasfm.gym_vector.CompanionVectorEnv`
with random actions (features, reward, info and autoresets included), the same with a small
numpy MLP choosing the actions from the observations (a policy's forward pass), and the bare
engine step of the same batch for reference; beside them ``num_single`` single
:class:`nasfm.gym.CompanionEnv` in Gymnasium's ``SyncVectorEnv`` and, if stable-baselines3 is
installed, in its ``DummyVecEnv`` (how an RL library steps today's environment). Nothing is
asserted: benchmarks report, tests check.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium
import numpy as np

from ..gym import CompanionEnv
from ..gym_vector import CompanionVectorEnv
from ..sim.engine import step
from .common import load_average
from .throughput import _blas_threads

__all__ = ["MLP", "bench_vector_env"]


class MLP:
    """A small tanh MLP in numpy (a policy's forward pass), seeded random weights."""

    def __init__(self, sizes: Sequence[int], seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.layers = [
            (rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32), np.zeros(b, np.float32))
            for a, b in zip(sizes[:-1], sizes[1:], strict=True)
        ]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < len(self.layers) - 1:
                x = np.tanh(x)
        return x


def _rate(env, steps: int, act: Callable[[np.ndarray], np.ndarray], repeat: int) -> dict:
    """Best env-steps/s of ``repeat`` runs of ``steps`` steps (after one warm-up run)."""
    obs, _ = env.reset(seed=0)
    best, episodes = 0.0, 0
    for r in range(repeat + 1):
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(act(obs))
            episodes += int(np.count_nonzero(term | trunc)) if r else 0
        if r:
            best = max(best, steps * env.num_envs / (time.perf_counter() - t0))
    return {"env_steps_per_s": best, "episodes_ended": episodes}


def _bare_step(env: CompanionVectorEnv, steps: int) -> float:
    world, accel = env.world, np.zeros((env.num_envs, 3))
    step(world, accel, env.sim_params)
    t0 = time.perf_counter()
    for _ in range(steps):
        world = step(world, accel, env.sim_params)
    return steps * env.num_envs / (time.perf_counter() - t0)


def _sb3_rate(env_type: str, n: int, steps: int) -> dict[str, Any]:
    try:  # stable-baselines3 is optional: the comparison is left out without it
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError:
        return {"installed": False}
    vec = DummyVecEnv([lambda: CompanionEnv(env_type=env_type) for _ in range(n)])
    rng = np.random.default_rng(0)
    vec.seed(0)
    vec.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        vec.step(rng.uniform(-3, 3, (n, 3)).astype(np.float32))
    return {"installed": True, "env_steps_per_s": steps * n / (time.perf_counter() - t0)}


def bench_vector_env(
    batch: int = 1024,
    steps: int = 200,
    env_types: Sequence[str] = ("K",),
    num_single: int = 8,
    hidden: int = 64,
    repeat: int = 2,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Env-steps/s of the vector environment and of single environments stepped by a wrapper.

    Args:
        batch: environments of the vector environment.
        steps: steps per measurement.
        env_types: a row per type (``Collision`` ends at the first contact: a row of many
            autoresets, whose cost is the generator's).
        num_single: single environments in the wrappers' rows (stable-baselines3's default
            ``n_envs`` is 8).
        hidden: width of the MLP's two hidden layers.
        repeat: measurements per figure (the best is reported).
        progress: called with a line per figure.
    """
    say = progress or (lambda _m: None)
    out: dict[str, Any] = {"batch": batch, "steps": steps, "load_before": load_average()}
    rng = np.random.default_rng(0)
    rows = []
    for t in env_types:
        env = CompanionVectorEnv(batch, t)
        n_obs = env.single_observation_space.shape[0]
        mlp = MLP([n_obs, hidden, hidden, 3])
        with _blas_threads(1):  # OpenBLAS's spinning threads starve numba's on 2 cores
            rand = _rate(env, steps, lambda o: rng.uniform(-3, 3, (batch, 3)), repeat)
            pol = _rate(env, steps, lambda o, f=mlp: np.clip(3.0 * f(o), -3, 3), repeat)
        bare = _bare_step(env, steps)
        rows.append({"env_type": t, "random": rand, "mlp": pol, "bare_step_env_steps_per_s": bare})
        say(f"{t}: {rand['env_steps_per_s']:,.0f} env-steps/s random, "
            f"{pol['env_steps_per_s']:,.0f} with the MLP, bare step {bare:,.0f}")  # fmt: skip
    out["vector"] = rows
    t = env_types[0]
    sync = gymnasium.vector.SyncVectorEnv([lambda: CompanionEnv(env_type=t)] * num_single)
    single = _rate(sync, max(steps // 4, 10), lambda o: rng.uniform(-3, 3, (num_single, 3)), 1)
    out["sync_vector_env"] = {"env_type": t, "num_envs": num_single, **single}
    say(f"{t}: SyncVectorEnv of {num_single}: {single['env_steps_per_s']:,.0f} env-steps/s")
    out["sb3_dummy_vec_env"] = _sb3_rate(t, num_single, max(steps // 4, 10))
    sb3 = out["sb3_dummy_vec_env"]
    say(
        f"{t}: stable-baselines3 DummyVecEnv of {num_single}: "
        + (f"{sb3['env_steps_per_s']:,.0f} env-steps/s" if sb3["installed"] else "not installed")
    )
    out["load_after"] = load_average()
    return out
