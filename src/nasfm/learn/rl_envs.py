"""Where the RL fine-tuning trains: a batch made of parts that fly under other conditions.

:func:`training_env` is the batch of :func:`nasfm.learn.rl.train_ppo` (its module says where it
trains). Under domain randomisation (``PPOConfig.realistic`` > 0) it is a :class:`ConcatEnv`:
the ideal environments in one :class:`~nasfm.learn.vector_env.BatchedCompanionEnv` and the
realistic ones in ``realistic_groups`` more, each flying one draw of
:func:`~nasfm.sim.randomise.randomised` of the ``quadrotor+mocap+gusts`` preset (a vehicle
scaled within :data:`~nasfm.sim.randomise.RANGES`, a command latency of 1 or 2 steps), drawn
from the run's seed: the environments a flight model, its sensing and its wind change are the
same types, indices and hazards as the ideal ones would be.

:class:`ConcatEnv` steps its parts one after the other and joins what they return (the
actions split by rows, observations, rewards, ends and every array of ``info`` concatenated
in order); resets split the seed so that environment ``i`` is seeded ``seed + i`` as in one
batch. Next-step autoreset only (what the PPO uses).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import SimParams
from ..sim.conditions import PRESETS
from ..sim.randomise import randomised
from ..stages import policy_stage
from .vector_env import BatchedCompanionEnv, RewardParams

__all__ = ["REALISTIC_PRESET", "ConcatEnv", "training_env"]

#: The realistic conditions the randomised part of the batch is drawn around.
REALISTIC_PRESET = "quadrotor+mocap+gusts"
#: The least generator index of an RL training environment (see :mod:`nasfm.learn.rl`).
RL_INDEX_START = 2_000_000


def _join(parts: Sequence[Any]) -> Any:
    """Concatenate arrays (and dicts of them, recursively) along the batch axis."""
    first = parts[0]
    if isinstance(first, dict):
        return {k: _join([p[k] for p in parts]) for k in first}
    return np.concatenate([np.asarray(p) for p in parts])


class ConcatEnv:
    """Batches stepped as one (see the module): the attributes the PPO reads, summed."""

    def __init__(self, parts: Sequence[BatchedCompanionEnv]) -> None:
        if not parts or len({p.obs_width for p in parts}) != 1:
            raise ValueError("ConcatEnv: one or more parts of one observation width")
        if any(p.same_step for p in parts):
            raise ValueError("ConcatEnv: next-step autoreset only")
        self.parts = tuple(parts)
        self.num_envs = sum(p.num_envs for p in parts)
        self.obs_width = parts[0].obs_width
        self.sim_params = parts[0].sim_params
        self.env_types = tuple(t for p in parts for t in p.env_types)
        self._edges = np.cumsum([0] + [p.num_envs for p in parts])

    def _split(self, a: np.ndarray) -> list[np.ndarray]:
        return [a[lo:hi] for lo, hi in zip(self._edges[:-1], self._edges[1:], strict=True)]

    def reset(self, *, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None):  # fmt: skip
        """Reset every part (``options["reset_mask"]`` split by rows)."""
        mask = (options or {}).get("reset_mask")
        masks = [None] * len(self.parts) if mask is None else self._split(np.asarray(mask))
        if seed is None or isinstance(seed, int | np.integer):
            seeds = [None if seed is None else int(seed) + lo for lo in self._edges[:-1]]
        else:
            seeds = [list(s) for s in self._split(np.asarray(seed))]
        out = [p.reset(seed=s, options=None if m is None else {"reset_mask": m})
               for p, s, m in zip(self.parts, seeds, masks, strict=True)]  # fmt: skip
        return _join([o for o, _ in out]), _join([i for _, i in out])

    def step(self, actions: np.ndarray):
        """Step every part with its rows of ``actions``."""
        a = np.asarray(actions).reshape(self.num_envs, 3)
        out = [p.step(x) for p, x in zip(self.parts, self._split(a), strict=True)]
        return tuple(_join([o[k] for o in out]) for k in range(5))


def training_env(
    stage: str, config: Any, sim: SimParams | None = None
) -> BatchedCompanionEnv | ConcatEnv:
    """The batch a stage's policy fine-tunes in, for ``config`` (a ``PPOConfig``; see
    :mod:`nasfm.learn.rl` and this module)."""
    s = policy_stage(stage)
    k = len(s.train_types)
    n = config.num_envs
    types = [s.train_types[i % k] for i in range(n)]
    second = [(i // k) % 2 == 1 for i in range(n)]
    waits = [second[i] and types[i] in s.dagger_waits for i in range(n)]
    reward: RewardParams = config.reward

    def part(rows: slice, conditions=None) -> BatchedCompanionEnv:
        return BatchedCompanionEnv(len(types[rows]), types[rows], seed=config.env_seed,
                                   layout=s.layout, reward=reward, sim_params=sim,
                                   index_start=RL_INDEX_START, passers_by=second[rows],
                                   waits=waits[rows], conditions=conditions)  # fmt: skip

    real = int(round(config.realistic * n))
    if real == 0:
        return part(slice(0, n))
    groups = max(1, min(config.realistic_groups, real))
    rng = np.random.default_rng((config.seed, 0x52454C))  # the draws: the run's seed
    edges = np.linspace(n - real, n, groups + 1).round().astype(int)
    parts = [part(slice(0, n - real))] if real < n else []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        parts.append(part(slice(lo, hi), randomised(PRESETS[REALISTIC_PRESET], rng)))
    return ConcatEnv(parts)
