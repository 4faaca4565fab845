"""Reinforcement learning in the batched environment: speed against stable-baselines3, and
what fine-tuning changes on fresh environments.

``python benchmarks/bench_rl.py speed --model M --stage KL [--steps N] [--envs B]``: env-steps/s
of training (rollouts and updates) of :func:`nasfm.learn.rl.train_ppo` and of
stable-baselines3's PPO (if installed) through a ``VecEnv`` adapter over the same batched
environment (same batch, rollout, epochs, minibatches, two hidden layers of 64, one torch thread),
interleaved ``--repeat`` times in this process; the ratio of the medians.

``python benchmarks/bench_rl.py fresh --model M --tuned T --stage KL [--n 100]``: the base and
the fine-tuned policy on the same ``n`` fresh environments of each of the stage's test types
(generator seed ``EVAL_SEED``, never a training seed), contact rates with 95 % intervals.
With ``--flight PRESET`` (a name of ``nasfm.sim.conditions.PRESETS``, e.g.
``quadrotor+mocap+gusts``) both fly the same environments in the ideal simulator and under the
preset, and ``flight`` gives each policy's rows there and its metric over its own ideal one.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from nasfm.gym_vector import CompanionVectorEnv
from nasfm.learn.models import load_model
from nasfm.learn.rl import PPOConfig, train_ppo, training_env
from nasfm.learn.rl_eval import EVAL_SEED, compare_fresh
from nasfm.learn.rl_policy import RESIDUAL_WIDTH
from nasfm.sim.conditions import PRESETS
from nasfm.stages import policy_stage

try:  # stable-baselines3 is optional: its row is left out without it
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv
except ImportError:
    PPO = VecEnv = None


if VecEnv is not None:

    class SB3Adapter(VecEnv):
        """stable-baselines3's ``VecEnv`` over :class:`CompanionVectorEnv` (SAME_STEP)."""

        def __init__(self, env: CompanionVectorEnv) -> None:
            self.env = env
            super().__init__(env.num_envs, env.single_observation_space,
                             env.single_action_space)  # fmt: skip
            self._actions = None

        def reset(self):
            obs, _ = self.env.reset(seed=0)
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, rew, term, trunc, info = self.env.step(self._actions)
            done = term | trunc
            infos = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(done).tolist():  # the ended ones only
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                stats = info["final_info"]["episode_stats"]
                infos[i]["episode"] = {"r": float(stats["return"][i]), "l": int(stats["length"][i])}
            return obs, rew.astype(np.float32), done, infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.env, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.env, method_name)(*args, **kwargs)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))


def _ours(base, stage: str, config: PPOConfig) -> float:
    t0 = time.perf_counter()
    train_ppo(base, stage, config)
    return config.steps / (time.perf_counter() - t0)


def _sb3(stage: str, config: PPOConfig) -> float:
    core = training_env(stage, config)
    s = policy_stage(stage)
    env = CompanionVectorEnv(config.num_envs, core.env_types, seed=config.env_seed,
                             layout=s.layout, autoreset_mode="SameStep",
                             index_start=core.index_start, passers_by=core.passers_by,
                             waits=core.waits)  # fmt: skip
    batch = config.num_envs * config.rollout // config.minibatches
    arch = list(config.hidden or (RESIDUAL_WIDTH,) * 2)
    model = PPO("MlpPolicy", SB3Adapter(env), n_steps=config.rollout, batch_size=batch,
                n_epochs=config.epochs, learning_rate=config.lr, seed=config.seed,
                policy_kwargs={"net_arch": arch}, device="cpu",
                verbose=0)  # fmt: skip
    t0 = time.perf_counter()
    model.learn(total_timesteps=config.steps)
    return config.steps / (time.perf_counter() - t0)


def speed(args) -> dict:
    torch.set_num_threads(1)
    base = load_model(args.model, kind="policy", stage=args.stage)
    config = PPOConfig(steps=args.steps, num_envs=args.envs)
    _ours(base, args.stage, config.model_copy(update={"steps": config.num_envs * 32}))  # warm
    rows: dict[str, list[float]] = {"ours": [], "sb3": []}
    for _ in range(args.repeat):  # interleaved: the load of the shared cores hits both
        rows["ours"].append(_ours(base, args.stage, config))
        if PPO is not None:
            rows["sb3"].append(_sb3(args.stage, config))
    out = {"steps": args.steps, "envs": args.envs, "runs": rows,
           "ours_median": statistics.median(rows["ours"])}  # fmt: skip
    if rows["sb3"]:
        out["sb3_median"] = statistics.median(rows["sb3"])
        out["ratio_ours_over_sb3"] = out["ours_median"] / out["sb3_median"]
    else:
        out["sb3"] = "not installed"
    return out


def fresh(args) -> dict:
    base = load_model(args.model, kind="policy", stage=args.stage)
    tuned = load_model(args.tuned, kind="policy", stage=args.stage)
    types = args.types.split(",") if args.types else policy_stage(args.stage).eval_types
    t0 = time.perf_counter()
    rows = compare_fresh(base, tuned, types, args.n, args.seed)
    out = {"seed": args.seed, "n": args.n, "rows": rows}
    if args.flight:
        if args.flight not in PRESETS:
            raise SystemExit(f"error: --flight {args.flight!r} is not one of {', '.join(PRESETS)}")
        flown = compare_fresh(base, tuned, types, args.n, args.seed, PRESETS[args.flight])
        for t, pair in flown.items():
            for name, r in pair.items():
                r["metric_over_ideal"] = r["metric"] / rows[t][name]["metric"]
        out["flight"] = {"preset": args.flight, "rows": flown}
    return {**out, "wall_s": time.perf_counter() - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--model", required=True)
    s.add_argument("--stage", required=True)
    s.add_argument("--steps", type=int, default=65_536)
    s.add_argument("--envs", type=int, default=256)
    s.add_argument("--repeat", type=int, default=2)
    f = sub.add_parser("fresh")
    f.add_argument("--model", required=True)
    f.add_argument("--tuned", required=True)
    f.add_argument("--stage", required=True)
    f.add_argument("--types", default="")
    f.add_argument("--n", type=int, default=100)
    f.add_argument("--seed", type=int, default=EVAL_SEED)
    f.add_argument("--flight", default="", help="also fly under this conditions preset")
    args = p.parse_args()
    print(json.dumps(speed(args) if args.what == "speed" else fresh(args), indent=1))


if __name__ == "__main__":
    main()
