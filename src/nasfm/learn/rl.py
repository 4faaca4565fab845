"""Reinforcement-learning fine-tuning of a trained policy: PPO in the batched environment.

A short PPO in the style of cleanrl's ``ppo_continuous_action.py``, over
:class:`~nasfm.learn.vector_env.BatchedCompanionEnv` (``num_envs`` environments in one batch,
Gymnasium's next-step autoreset: a transition whose ``info["autoreset"]`` is True is no
transition and is masked out). The policy is :class:`~nasfm.learn.rl_policy.ResidualActorCritic`:
the frozen base policy's command plus a residual that starts at zero, so update 0 flies the base
policy exactly. Before the first rollout the base policy alone flies each environment for a
random 0..``handover_s`` s (:func:`_handover`), so the batch is spread over whole episodes and
PPO sees their late states too, not only the first seconds of each. The loss adds
``residual_weight * mean(|residual|² / a_max²)``, a price for leaving the base. Actions are
clipped to the drone's limits (``SimParams.a_max``) when flown;
the log-probabilities are those of the unclipped draws, as in cleanrl. The first ``warmup``
updates train the critic alone (its advantages are noise before), and the critic's output is
scaled by ``1 / (1 - gamma)``, the size of a return, so it starts near the right scale.

**Where it trains** (:func:`training_env`): the stage's own train types
(:data:`nasfm.stages.STAGES`), environment ``i`` of type ``train_types[i % k]``; every second
environment of a type generated with passers-by crossing the companion's path, and of the
stage's ``dagger_waits`` types every second one with its companion standing at its goals;
indices drawn from ``[RL_INDEX_START, 2³¹ − 1)`` at the run's generator seed, past every thesis
set (:data:`~nasfm.world.splits.SPLITS`), DAgger's fresh environments and the experiments' ones:
never a validation or test environment. The simulator's social-force people feel no force
from the drone: they never yield to it, like the recorded walkers. With ``realistic`` > 0 that
part of the batch flies randomised quadrotor + mocap + gusts draws
(:mod:`nasfm.learn.rl_envs`).

**The reward** is :data:`RL_REWARD`: the batched environment's (the proxemic metric per frame
minus contact and command costs) with its safety shaping on (:mod:`nasfm.learn.rl_reward`: a
proximity cost as the clearance to a person, and less to the static world, falls below
0.3 m; a cost per contact begun; a person contact ends the episode, so what would follow is
lost too).

**Seeded**: ``torch.manual_seed(seed)``, a torch generator of ``seed`` for the action noise, a
numpy generator of ``seed`` for the minibatches, the environments reset with ``seed``; one
torch thread, deterministic algorithms (restored afterwards). Same seed, same weights.

**Per update** one record (:func:`train_ppo`'s curve, and a line to ``log``): env-steps so far,
the mean return, metric and contact rates of the episodes that ended in it (None if none did),
the fraction of flown frames touching anything and touching a person, the mean reward per
frame, the residual's RMS, wall seconds so far.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import Field

from ..config import Frozen
from ..io_utils import atomic_write_text
from ..sim.state import Contact
from ..stages import model_stem, policy_stage
from .models import Model, load_model, save_model
from .rl_envs import RL_INDEX_START, ConcatEnv, training_env
from .rl_policy import ResidualActorCritic, fold
from .vector_env import KIND_NAMES, BatchedCompanionEnv, RewardParams

__all__ = [
    "RL_INDEX_START",
    "RL_REWARD",
    "RL_SUFFIX",
    "PPOConfig",
    "fine_tune_file",
    "train_ppo",
    "training_env",
]


#: The reward PPO fine-tunes on: the batched environment's, with its safety shaping on
#: (:class:`~nasfm.learn.vector_env.RewardParams`; the frame's metric is at most 1).
RL_REWARD = RewardParams(
    end_on_person=True,
    person_onset_cost=50.0,
    obstacle_onset_cost=5.0,
    proximity_cost=2.0,
    obstacle_proximity_cost=0.5,
)

#: What fine-tuning adds to the base's variant name (``mlp3-dagger`` -> ``mlp3-dagger-rl``).
RL_SUFFIX = "-rl"


class PPOConfig(Frozen):
    """PPO's settings (cleanrl's defaults where they fit a few seconds of training; the rollout,
    epochs, learning rate and residual price chosen on fresh environments: with 32 steps, 4
    epochs, 3e-4 and 1.0 the residual stayed at 0.1 m/s² and the contacts where they were)."""

    steps: int = Field(200_000, ge=1, description="environment-steps to train, in all")
    num_envs: int = Field(256, ge=1, description="environments in the batch")
    rollout: int = Field(16, ge=1, description="steps per environment per update")
    epochs: int = Field(8, ge=1, description="passes over each rollout")
    minibatches: int = Field(4, ge=1, description="minibatches per pass")
    lr: float = Field(1e-3, gt=0, description="Adam's learning rate")
    gamma: float = Field(0.99, gt=0, le=1, description="discount per step")
    gae_lambda: float = Field(0.95, ge=0, le=1, description="GAE's lambda")
    clip: float = Field(0.2, gt=0, description="PPO's ratio clip")
    vf_coef: float = Field(0.5, ge=0, description="weight of the value loss")
    ent_coef: float = Field(0.0, ge=0, description="weight of the entropy bonus")
    max_grad_norm: float = Field(0.5, gt=0, description="gradient norm clip")
    residual_weight: float = Field(0.1, ge=0, description="times mean |residual|² / a_max²")
    warmup: int = Field(2, ge=0, description="first updates that train the critic alone")
    init_std: float = Field(0.5, gt=0, description="initial action noise, m/s²")
    handover_s: float = Field(
        30.0,
        ge=0,
        description="each environment is first flown by the base policy for a uniform random "
        "0..handover_s s before PPO takes over (about one episode of the policy stages' types; "
        "0: every environment starts at t = 0)",
    )
    hidden: tuple[int, ...] | None = Field(
        None, description="residual's and critic's widths (default: 64 per base hidden layer)"
    )
    seed: int = Field(0, ge=0, description="torch, noise, minibatches and environment resets")
    env_seed: int = Field(0, ge=0, description="the environments' generator seed")
    threads: int = Field(1, ge=1, description="torch threads (a fixed count: deterministic)")
    reward: RewardParams = RL_REWARD
    realistic: float = Field(
        0.0,
        ge=0,
        le=1,
        description="part of the batch flown under randomised realistic "
        "conditions (quadrotor + mocap + gusts, vehicle and latency drawn: nasfm.learn.rl_envs)",
    )
    realistic_groups: int = Field(4, ge=1, description="vehicle draws in the realistic part")


@contextlib.contextmanager
def _torch_session(threads: int) -> Iterator[None]:
    """Deterministic algorithms and a fixed thread count, restored on exit."""
    prev = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev[1])
        torch.set_num_threads(prev[0])


def _record(steps: int, t0: float, frames: np.ndarray, ended: dict[str, list], reward: float,
            residual: float) -> dict[str, Any]:  # fmt: skip
    """One update's line of the learning curve."""
    n = len(ended["return"])
    any_contact = [c > 0 for c in ended["contacts"]]
    return {
        "env_steps": steps,
        "episodes": n,
        "return": float(np.mean(ended["return"])) if n else None,
        "metric": float(np.mean(ended["metric"])) if n else None,
        "contact_rate": float(np.mean(any_contact)) if n else None,
        "person_rate": float(np.mean([p > 0 for p in ended["person"]])) if n else None,
        "contact_frames": float(frames[0]),
        "person_frames": float(frames[1]),
        "reward_per_frame": reward,
        "residual_rms": residual,
        "wall_s": time.perf_counter() - t0,
    }


def _say(r: dict[str, Any]) -> str:
    def f(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    return (f"{r['env_steps']:>9,} env-steps  return {f(r['return'], '8.2f')}  metric "
            f"{f(r['metric'], '.3f')}  contact rate {f(r['contact_rate'], '.3f')} "
            f"({r['episodes']} episodes; frames {r['contact_frames']:.4f})  "
            f"{r['wall_s']:.1f} s")  # fmt: skip


def _handover(ac, env: BatchedCompanionEnv, obs: np.ndarray, seconds: float,
              rng: np.random.Generator) -> tuple[np.ndarray, int]:  # fmt: skip
    """Fly the base policy until environment ``i`` is ``k_i`` frames into an episode, ``k_i``
    uniform in [0, ``seconds`` / dt): environment ``i`` starts again (a masked
    reset) ``K − k_i`` frames into the ``K = max k`` frames flown, so the batch starts spread
    over whole episodes (an environment whose episode ends on the way goes on in its next).
    Returns the observations and the env-steps flown."""
    k = np.floor(rng.random(env.num_envs) * seconds / env.sim_params.dt).astype(np.int64)
    K = int(k.max(initial=0))
    if K == 0:
        return obs, 0
    a_max = env.sim_params.a_max
    start = K - k
    for s in range(K):
        rows = start == s
        if rows.any() and s > 0:
            obs, _ = env.reset(options={"reset_mask": rows})
        obs, *_ = env.step(np.clip(ac.base_command(obs), -a_max, a_max))
    return obs, K * env.num_envs


def _gae(rew, val, term, done, valid, gamma: float, lam: float) -> np.ndarray:
    """Advantages (T, N): ``val`` (T + 1, N), the value after the last step included."""
    T = rew.shape[0]
    adv = np.zeros_like(rew)
    last = np.zeros(rew.shape[1])
    for t in range(T - 1, -1, -1):
        delta = rew[t] + gamma * val[t + 1] * (1.0 - term[t]) - val[t]
        last = np.where(valid[t], delta + gamma * lam * (1.0 - done[t]) * last, 0.0)
        adv[t] = last
    return adv


class _Rollout:
    """The buffers of one rollout: ``T`` steps of ``N`` environments, allocated once."""

    def __init__(self, T: int, N: int, F: int) -> None:
        self.T = T
        self.obs = np.zeros((T, N, F), np.float32)
        self.base = np.zeros((T, N, 3), np.float32)
        self.act = np.zeros((T, N, 3), np.float32)
        self.logp = np.zeros((T, N), np.float32)
        self.val = np.zeros((T + 1, N))  # the value after the last step included
        self.rew, self.term, self.done, self.valid = (np.zeros((T, N)) for _ in range(4))

    def collect(self, ac, env, obs: np.ndarray, noise: torch.Generator):
        """Fly ``T`` steps; the last observation, the (any, person) contact frames, the ended
        episodes' figures."""
        a_max = env.sim_params.a_max
        ended: dict[str, list] = {"return": [], "metric": [], "contacts": [], "person": []}
        frames = np.zeros(2)
        for t in range(self.T):
            base = ac.base_command(obs).astype(np.float32)
            o, b = torch.from_numpy(obs), torch.from_numpy(base)
            with torch.no_grad():
                dist, _ = ac.dist(o, b)
                act = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=noise)
                self.logp[t] = dist.log_prob(act).sum(1).numpy()
                self.val[t] = ac.value(o).numpy()
            self.obs[t], self.base[t], self.act[t] = obs, base, act.numpy()
            obs, r, te, tr, info = env.step(np.clip(act.numpy(), -a_max, a_max))
            self.rew[t], self.term[t], self.done[t] = r, te, te | tr
            self.valid[t] = ~info["autoreset"]
            bits = info["contact"][~info["autoreset"]].astype(np.int64)
            frames += [np.count_nonzero(bits), np.count_nonzero(bits & int(Contact.PERSON))]
            stats, mask = info["episode_stats"], info["_episode_stats"]
            ended["return"] += stats["return"][mask].tolist()
            ended["metric"] += stats["metric"][mask].tolist()
            ended["contacts"] += sum(stats[f"contacts_{k}"][mask] for k in KIND_NAMES).tolist()
            ended["person"] += stats["contacts_person"][mask].tolist()
        with torch.no_grad():
            self.val[self.T] = ac.value(torch.from_numpy(obs)).numpy()
        return obs, frames, ended

    def batch(self, gamma: float, lam: float) -> dict[str, torch.Tensor]:
        """The valid transitions, flat, with their advantages and returns."""
        adv = _gae(self.rew, self.val, self.term, self.done, self.valid, gamma, lam)
        keep = self.valid.reshape(-1) > 0
        n = keep.size

        def flat(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a.reshape(n, *a.shape[2:])[keep]))

        return {"obs": flat(self.obs), "base": flat(self.base), "act": flat(self.act),
                "logp": flat(self.logp), "adv": flat(adv.astype(np.float32)),
                "ret": flat((adv + self.val[: self.T]).astype(np.float32))}  # fmt: skip


def _update(ac, optim, batch: dict[str, torch.Tensor], config: PPOConfig, a_max: float,
            rng: np.random.Generator, actor: bool) -> float:  # fmt: skip
    """PPO's epochs over one rollout (valid transitions only; the critic alone where ``actor``
    is False); the residual's RMS, m/s²."""
    n = batch["obs"].shape[0]
    size = max(1, n // config.minibatches)
    for _ in range(config.epochs):
        order = torch.from_numpy(rng.permutation(n))
        for start in range(0, n, size):
            idx = order[start : start + size]
            dist, residual = ac.dist(batch["obs"][idx], batch["base"][idx])
            logp = dist.log_prob(batch["act"][idx]).sum(1)
            ratio = (logp - batch["logp"][idx]).exp()
            adv = batch["adv"][idx]
            adv = (adv - adv.mean()) / (adv.std(unbiased=False) + 1e-8)
            pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - config.clip, 1 + config.clip))
            v_loss = 0.5 * ((ac.value(batch["obs"][idx]) - batch["ret"][idx]) ** 2).mean()
            leave = (residual**2).sum(1).mean() / a_max**2
            act_loss = (pg.mean() - config.ent_coef * dist.entropy().sum(1).mean()
                        + config.residual_weight * leave)  # fmt: skip
            loss = config.vf_coef * v_loss + (act_loss if actor else 0.0)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(ac.parameters(), config.max_grad_norm)
            optim.step()
    with torch.no_grad():
        _, residual = ac.dist(batch["obs"], batch["base"])
    return float(residual.pow(2).sum(1).mean().sqrt())


def train_ppo(
    base: Model,
    stage: str,
    config: PPOConfig | None = None,
    env: BatchedCompanionEnv | ConcatEnv | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[Model, ResidualActorCritic, list[dict[str, Any]]]:
    """Fine-tune ``base`` by PPO for ``config.steps`` env-steps (see the module).

    Args:
        base: the trained policy (a tanh MLP of the stage's layout), e.g. the DAgger one.
        stage: the policy stage whose train types it trains among.
        config: PPO's settings.
        env: instead of :func:`training_env`, this batch (``num_envs`` is then its size).
        log: called with one line per update.

    Returns:
        The folded policy model (:func:`~nasfm.learn.rl_policy.fold`; its metadata's
        ``rl`` holds the settings and the curve), the actor-critic, the learning curve.
    """
    config = config or PPOConfig()
    env = env or training_env(stage, config)
    if env.obs_width != len(base.feature_names):
        raise ValueError(f"{base.path or base.stem}: layout {base.layout!r}, the environments "
                         f"give {env.obs_width} features")  # fmt: skip
    N, T, a_max = env.num_envs, config.rollout, env.sim_params.a_max
    updates = max(1, -(-config.steps // (N * T)))
    curve: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    with _torch_session(config.threads):
        torch.manual_seed(config.seed)
        noise = torch.Generator().manual_seed(config.seed)
        rng = np.random.default_rng(config.seed)
        ac = ResidualActorCritic(base, config.hidden, config.init_std, 1.0 / (1.0 - config.gamma))
        optim = torch.optim.Adam(ac.parameters(), lr=config.lr, eps=1e-5)
        obs, _ = env.reset(seed=config.seed)
        obs, handed = _handover(ac, env, obs, config.handover_s, rng)
        roll = _Rollout(T, N, obs.shape[1])
        for u in range(updates):
            obs, frames, ended = roll.collect(ac, env, obs, noise)
            batch = roll.batch(config.gamma, config.gae_lambda)
            residual = _update(ac, optim, batch, config, a_max, rng, u >= config.warmup)
            flown = roll.valid.sum()
            reward = float((roll.rew * roll.valid).sum() / max(flown, 1))
            curve.append(_record((u + 1) * N * T, t0, frames / max(flown, 1), ended, reward,
                                 residual))  # fmt: skip
            if log is not None:
                log(_say(curve[-1]))
    record = {"method": "ppo", "stage": stage, "config": config.model_dump(mode="json"),
              "handover_env_steps": handed, "curve": curve,
              "wall_s": time.perf_counter() - t0}  # fmt: skip
    return fold(ac, {"rl": record}), ac, curve


def fine_tune_file(
    model: str | os.PathLike[str],
    stage: str,
    out: str | os.PathLike[str],
    config: PPOConfig | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[Path, Path, list[dict[str, Any]]]:
    """``nasfm learn rl``: fine-tune a policy file, write the model and its learning curve.

    Args:
        model: a trained policy model file of ``stage`` (e.g. ``policy-KL-mlp3-dagger.npz``).
        stage: the policy stage.
        out: the model file to write, or a folder (then ``policy-<stage>-<variant>-rl.npz``);
            the curve goes beside it as ``<stem>.curve.json``.
        config: PPO's settings.
        log: called with one line per update.

    Returns:
        The model file, the curve file, the curve.

    Raises:
        ValueError: one line: a file that is no policy of the stage, not a tanh MLP, or an
            output named as another model's file.
    """
    base = load_model(model, kind="policy", stage=policy_stage(stage).name)
    variant = str(base.metadata.get("variant", base.name)) + RL_SUFFIX
    stem = model_stem("policy", stage, variant)
    out = Path(out)
    path = out / f"{stem}.npz" if out.is_dir() else out.with_suffix(".npz")
    if path.name.startswith("policy-") and path.stem != stem:
        raise ValueError(f"{out}: a policy file of this model is named {stem}.npz "
                         f"(or give a folder, or a name not starting with policy-)")  # fmt: skip
    tuned, _, curve = train_ppo(base, stage, config, log=log)
    tuned.metadata["variant"] = variant
    tuned.metadata["rl"]["base_file"] = str(base.path)
    written = save_model(tuned, path)
    curve_path = written.with_name(f"{written.stem}.curve.json")
    atomic_write_text(curve_path, json.dumps({"model": str(written), **tuned.metadata["rl"]},
                                             indent=1))  # fmt: skip
    return written, curve_path, curve
