"""PPO fine-tuning of a policy (nasfm.learn.rl): it starts as the base policy, is seeded, learns.

The base is a tiny policy fitted in a second to a follow law that aims 0.3 m beside and above
the companion's predicted centre (deploy_models' law with a short offset): it touches its
person in most frames near it. A short PPO run in K environments of 6 s must touch less.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scipy.stats import binomtest
from typer.testing import CliRunner

import deploy_models
from nasfm.cli import app
from nasfm.cli.learn import RL_DEFAULT_ENVS, RL_DEFAULT_HANDOVER, RL_DEFAULT_STEPS
from nasfm.config import CONTROL_RATE, SimParams
from nasfm.evaluation import evaluate as evaluate_module
from nasfm.intervals import rate_interval
from nasfm.learn import rl_eval
from nasfm.learn.fastmlp import FastModel
from nasfm.learn.models import load_model, save_model
from nasfm.learn.rl import RL_INDEX_START, PPOConfig, _handover, train_ppo, training_env
from nasfm.learn.rl_eval import evaluate
from nasfm.learn.rl_policy import ResidualActorCritic, fold
from nasfm.learn.rl_reward import RewardParams, obstacle_closeness
from nasfm.learn.train import TrainConfig, fit
from nasfm.learn.vector_env import BatchedCompanionEnv
from nasfm.world.generate import generate
from nasfm.world.geometry import clearance
from nasfm.world.splits import SPLITS

SHORT = 6.0  # s, the episodes' time limit here


@pytest.fixture(scope="module")
def base():
    law = deploy_models.OFFSET
    deploy_models.OFFSET = np.array([0.0, -0.3, 0.3])
    try:
        data = deploy_models.datasets(n=1500)["policy"]
    finally:
        deploy_models.OFFSET = law
    return fit("policy", "mlp3", data, TrainConfig(epochs=15, lr=5e-3, batch_size=256))


def _specs(seed: int, n: int) -> list:
    return [generate("K", i, seed).model_copy(update={"time_limit": SHORT}) for i in range(n)]


def _train(base, steps: int, n: int = 32, seed: int = 0, warmup: int = 2, handover: float = 0.0):
    env = BatchedCompanionEnv(n, specs=_specs(3, n), layout="full")
    config = PPOConfig(steps=steps, num_envs=n, rollout=30, lr=3e-3, epochs=10, minibatches=8,
                       seed=seed, warmup=warmup, hidden=(16, 16), handover_s=handover)  # fmt: skip
    return train_ppo(base, "KL", config, env=env)


def test_update_zero_flies_the_base_policy_exactly(base):
    ac = ResidualActorCritic(base)
    env = BatchedCompanionEnv(8, specs=_specs(5, 8), layout="full")
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step(FastModel(base).predict(obs))
    cmd = ac.base_command(obs)
    assert np.abs(cmd).max() > 0.1  # a command that says something
    b = torch.from_numpy(cmd.astype(np.float32))
    dist, residual = ac.dist(torch.from_numpy(obs), b)
    assert torch.equal(residual, torch.zeros_like(residual))
    assert torch.equal(dist.mean, b)  # bit for bit
    folded = FastModel(fold(ac)).predict(obs)
    np.testing.assert_allclose(folded, cmd, rtol=0, atol=1e-5)


def test_same_seed_same_weights_and_the_folded_file_flies_the_mean(base, tmp_path):
    model_a, ac_a, curve_a = _train(base, 16 * 30 * 2, n=16, warmup=1, handover=2.0)
    model_b, ac_b, curve_b = _train(base, 16 * 30 * 2, n=16, warmup=1, handover=2.0)
    _, ac_c, _ = _train(base, 16 * 30, n=16, seed=1, warmup=1, handover=2.0)
    for (name, a), b in zip(ac_a.state_dict().items(), ac_b.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    assert not torch.equal(ac_a.residual[0].weight, ac_c.residual[0].weight)
    assert [r["contact_frames"] for r in curve_a] == [r["contact_frames"] for r in curve_b]
    assert len(curve_a) == 2 and curve_a[-1]["env_steps"] == 16 * 30 * 2
    # the folded model, saved and loaded as any policy, commands the actor's mean
    path = save_model(model_a, tmp_path / "policy-KL-mlp3-rl.npz")
    loaded = load_model(path, kind="policy", stage="KL", layout="full")
    assert loaded.metadata["rl"]["curve"] == curve_a
    obs, _ = BatchedCompanionEnv(8, specs=_specs(6, 8), layout="full").reset(seed=0)
    base_cmd = ac_a.base_command(obs).astype(np.float32)
    mean, residual = ac_a.dist(torch.from_numpy(obs), torch.from_numpy(base_cmd))
    assert residual.abs().max() > 1e-3  # it has left the base
    np.testing.assert_allclose(FastModel(loaded).predict(obs), mean.mean.detach().numpy(),
                               rtol=0, atol=1e-4)  # fmt: skip


def test_training_touches_people_less_on_fresh_environments(base):
    model, _, curve = _train(base, 32 * 30 * 10)
    assert curve[-1]["residual_rms"] > 0
    before, after = FastModel(base), FastModel(model)
    ratios = []
    for seed in (11, 12, 13):  # generator seeds the training never saw
        specs = _specs(seed, 16)
        b = evaluate(before.predict, specs, "full")
        a = evaluate(after.predict, specs, "full")
        assert b["contact_frames"] > 0.05  # the base does touch
        assert a["contact_frames"] < b["contact_frames"]
        ratios.append(a["contact_frames"] / b["contact_frames"])
    assert np.mean(ratios) < 0.8, ratios  # measured: 0.52, 0.89, 0.70


def test_the_handover_spreads_the_batch_over_its_episodes(base):
    ac = ResidualActorCritic(base)
    env = BatchedCompanionEnv(16, specs=_specs(7, 16), layout="full")
    obs, _ = env.reset(seed=0)
    obs, flown = _handover(ac, env, obs, SHORT, np.random.default_rng(0))
    t = env.world.time
    K = round(flown / 16)  # the frames flown: the latest start's, all environments stepped
    assert flown == K * 16 and 0.8 * SHORT * CONTROL_RATE < K <= SHORT * CONTROL_RATE
    assert t.min() < 1.0 and t.max() > SHORT - 1.5 and len(np.unique(t)) > 8  # spread
    np.testing.assert_array_equal(obs, env._observe(env.world))
    env2 = BatchedCompanionEnv(16, specs=_specs(7, 16), layout="full")
    obs2, _ = env2.reset(seed=0)
    assert _handover(ac, env2, obs2, 0.0, np.random.default_rng(0))[1] == 0  # off: all at t = 0


def test_training_environments_are_the_stages_types_past_every_thesis_set():
    env = training_env("KL", PPOConfig(num_envs=8, env_seed=4))
    env.reset(seed=0)
    assert set(env.env_types) == {"K", "L"} and env.passers_by.tolist() == [0, 0, 1, 1] * 2
    assert (env.env_index >= RL_INDEX_START).all() and max(
        s.count for s in SPLITS.values()
    ) < RL_INDEX_START
    ab = training_env("AB", PPOConfig(num_envs=4))
    assert ab.waits.tolist() == [False, False, True, True]  # the stage's dagger_waits types
    lab = training_env("Lab", PPOConfig(num_envs=2))  # passers-by its room cannot hold: none
    lab.reset(seed=0)
    assert lab.passers_by.tolist() == [False, True]
    assert lab.world.people_mask.sum(1).tolist() == [1, 1]


def test_nasfm_learn_rl_writes_the_model_and_its_curve(base, tmp_path):
    default = PPOConfig()
    assert (default.steps, default.num_envs, default.handover_s) == (
        RL_DEFAULT_STEPS, RL_DEFAULT_ENVS, RL_DEFAULT_HANDOVER)  # fmt: skip
    src = save_model(base, tmp_path / "policy-KL-mlp3.npz")
    run = CliRunner().invoke(app, ["learn", "rl", "--model", str(src), "--stage", "KL",
                                   "--steps", "64", "--envs", "4", "--out", str(tmp_path),
                                   "--handover", "1", "--json"])  # fmt: skip
    assert run.exit_code == 0, run.output
    out = json.loads(run.output)
    rollout = 4 * PPOConfig().rollout  # 64 env-steps: one update of 4 environments
    assert out["model"] == str(tmp_path / "policy-KL-mlp3-rl.npz") and out["env_steps"] == rollout
    curve = json.loads(Path(out["curve"]).read_text())
    assert [r["env_steps"] for r in curve["curve"]] == [rollout]
    assert curve["handover_env_steps"] > 0
    assert load_model(out["model"], stage="KL").metadata["variant"] == "mlp3-rl"
    bad = [  # one line each, naming what is wrong, no traceback
        (["--model", str(tmp_path / "none.npz"), "--stage", "KL"], "none.npz"),
        (["--model", str(src), "--stage", "AB"], "stage 'AB'"),
        (["--model", str(src), "--stage", "KL", "--out", str(tmp_path / "policy-KL-x.npz")],
         "policy-KL-mlp3-rl.npz"),
    ]  # fmt: skip
    for args, said in bad:
        args = args if "--out" in args else [*args, "--out", str(tmp_path / "o.npz")]
        run = CliRunner().invoke(app, ["learn", "rl", *args, "--steps", "8", "--envs", "2"])
        assert run.exit_code == 1 and said in run.output, run.output
        assert "Traceback" not in run.output and run.output.count("\n") == 1, run.output


def test_nasfm_learn_rl_realistic_trains_a_part_under_realistic_flight(base, tmp_path):
    src = save_model(base, tmp_path / "policy-KL-mlp3.npz")
    common = ["learn", "rl", "--model", str(src), "--stage", "KL", "--steps", "64",
              "--envs", "4", "--handover", "0", "--json"]  # fmt: skip
    for bad in ("1.5", "-0.1", "nan"):  # one line naming the option, no traceback
        run = CliRunner().invoke(app, [*common, "--realistic", bad, "--out", str(tmp_path)])
        assert run.exit_code == 1 and "--realistic" in run.output, run.output
        assert "Traceback" not in run.output and run.output.count("\n") == 1, run.output
    assert not (tmp_path / "policy-KL-mlp3-rl.npz").exists()
    run = CliRunner().invoke(app, [*common, "--realistic", "0.5", "--out", str(tmp_path)])
    assert run.exit_code == 0, run.output
    out = json.loads(run.output)
    assert out["env_steps"] == 4 * PPOConfig().rollout
    curve = json.loads(Path(out["curve"]).read_text())
    assert curve["config"]["realistic"] == 0.5
    env = training_env("KL", PPOConfig(num_envs=4, realistic=0.5))
    assert [p.conditions is None for p in env.parts] == [True, False, False]  # 2 ideal, 2 drawn
    assert np.isfinite(curve["curve"][0]["reward_per_frame"])


def test_the_static_world_can_have_its_own_proximity_margin():
    sim = SimParams()
    env = BatchedCompanionEnv(1, specs=[generate("K", 0, 0)], layout="full")
    env.reset(seed=0)
    drone = env.world.drone_pos.copy()
    drone[0, 2] = sim.collision_radius + 0.45  # 0.45 m above the floor, the nearest surface
    w = SimpleNamespace(solids=env.world.solids, drone_pos=drone)
    assert clearance(w.solids, drone[:, None, :])[0, 0] == pytest.approx(
        sim.collision_radius + 0.45
    )
    wide = RewardParams(obstacle_margin=0.6)  # (1 - 0.45 / 0.6)² = 1/16
    assert obstacle_closeness(w, sim, wide)[0] == pytest.approx(0.0625, abs=1e-12)
    assert obstacle_closeness(w, sim, RewardParams())[0] == 0.0  # beyond the person margin, 0.3


def test_one_rate_interval_for_the_rl_comparison_and_the_report():
    assert rl_eval.rate_interval is evaluate_module.rate_interval is rate_interval
    for n in (1, 7, 100):  # Wilson's interval, as scipy computes it, for every count
        for k in range(n + 1):
            ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
            assert rate_interval(k, n) == pytest.approx((ci.low, ci.high), rel=1e-9, abs=1e-15)
    assert rate_interval(0, 100)[0] == 0.0 and rate_interval(100, 100)[1] == 1.0
    lo, hi = rate_interval(15, 100)
    assert lo < 0.15 < hi and hi - lo < 0.15
    with pytest.raises(ValueError, match="101 events in 100"):
        rate_interval(101, 100)


def test_a_residual_that_cannot_fold_is_refused_before_training(base):
    with pytest.raises(ValueError, match="2 hidden layers; the residual must have as many"):
        ResidualActorCritic(base, hidden=(32,))
    linear = deploy_models.datasets(n=300)["policy"]
    with pytest.raises(ValueError, match="tanh MLP policy"):
        ResidualActorCritic(fit("policy", "linear", linear))


def test_the_realistic_part_flies_its_draws_and_the_batch_is_its_parts_joined():
    config = PPOConfig(num_envs=8, realistic=0.5, realistic_groups=2, seed=3)
    env = training_env("KL", config)
    ideal, *real = env.parts
    assert [p.num_envs for p in env.parts] == [4, 2, 2] and ideal.conditions is None
    for p in real:  # quadrotor + mocap + gusts, each its own vehicle and latency draw
        c = p.conditions
        assert (c.flight, c.wind.mode, c.sensing.mode) == ("quadrotor", "gusts", "mocap")
        assert c.sensing.command_latency in (1, 2) and c.vehicle
    assert real[0].conditions != real[1].conditions
    assert env.env_types == training_env("KL", PPOConfig(num_envs=8)).env_types
    alone = training_env("KL", config).parts  # the same parts, stepped one by one
    obs, _ = env.reset(seed=5)
    starts = (0, 4, 6)
    parts = [p.reset(seed=5 + lo)[0] for p, lo in zip(alone, starts, strict=True)]
    np.testing.assert_array_equal(obs, np.concatenate(parts))
    rng = np.random.default_rng(0)
    for _ in range(20):
        act = rng.uniform(-2.0, 2.0, (8, 3))
        obs, reward, *_, info = env.step(act)
        each = [p.step(act[lo : lo + p.num_envs]) for p, lo in zip(alone, starts, strict=True)]
        np.testing.assert_array_equal(obs, np.concatenate([o[0] for o in each]))
        np.testing.assert_array_equal(reward, np.concatenate([o[1] for o in each]))
    # a realistic environment is observed as sensed (mocap), rewarded as it truly is
    p = env.parts[1]
    assert not np.allclose(obs[4:6], p._observe(p.world))
    np.testing.assert_array_equal(info["metric"][4:6], p._metric(p.world))
    np.testing.assert_array_equal(obs[:4], ideal._observe(ideal.world))
    obs, info = env.reset(options={"reset_mask": np.arange(8) < 3})  # the parts' own: none
    assert info["autoreset"].tolist() == [True] * 3 + [False] * 5 and np.isfinite(obs).all()


def test_the_fresh_comparison_flies_all_types_in_one_batch_as_each_alone(base, monkeypatch):
    def short(t, i, seed):  # episodes of 4 s: the comparison's bookkeeping, cheaply
        return generate(t, i, seed).model_copy(update={"time_limit": 4.0})

    monkeypatch.setattr(rl_eval, "generate", short)
    rows = rl_eval.compare_fresh(base, base, ("K", "C"), n=2, seed=17)
    for t in ("K", "C"):
        alone = evaluate(FastModel(base).predict, [short(t, i, 17) for i in range(2)], "full")
        assert rows[t]["base"] == rows[t]["tuned"] == alone, t
        assert alone["person_ci"] == rate_interval(alone["with_person"], 2)
    assert rows["K"]["base"]["contact_frames"] != rows["C"]["base"]["contact_frames"]
