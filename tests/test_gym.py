"""The Gymnasium wrapper: API conformance, rewards, termination, environment sources."""

from __future__ import annotations

import sys
import types
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from nasfm.gym import CompanionEnv
from nasfm.perception.features import feature_vector
from nasfm.perception.predictor import ConstantVelocityPredictor
from nasfm.sim.state import Contact, Outcome, from_specs
from nasfm.world.metric import proxemic_score
from nasfm.world.spec import parse_env, save_env


def env(**kw):
    base = {
        "drone": {"position": [0.0, -1.5, 2.2]},
        "companion": {"position": [0.0, 0.0], "goals": [[6.0, 0.0]]},
        "bots": [{"start": [3.0, -3.0], "goal": [3.0, 3.0]}],
        "time_limit": 2.0,
    }
    base.update(kw)
    return parse_env(base)


@pytest.mark.parametrize("layout, n", [("full", 15), ("vertical", 13)])
def test_check_env(layout, n):
    e = CompanionEnv(env(), layout=layout)
    assert e.observation_space.shape == (n,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the advice on unbounded / unnormalised Boxes
        check_env(e.unwrapped)


def test_short_episode():
    spec = env()
    e = CompanionEnv(spec)
    obs, info = e.reset(seed=0)
    w0 = from_specs([spec])
    expected = feature_vector(w0, ConstantVelocityPredictor().predict(w0))[0].astype(np.float32)
    np.testing.assert_array_equal(obs, expected)
    assert obs.dtype == np.float32 and info["outcome"] is Outcome.RUNNING
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = e.step(np.array([0.1, 0.0, 0.0], np.float32))
        steps += 1
        assert e.observation_space.contains(obs)
        w = e.world
        centre = np.array([[*w.companion_pos[0], 1.2]])
        assert reward == pytest.approx(float(proxemic_score(centre, w.drone_pos)[0]))
        assert 0.0 <= reward <= 1.0
    assert steps == 60 and truncated and not terminated
    assert info["outcome"] is Outcome.TIMEOUT and info["time"] == pytest.approx(2.0)


def test_reaching_the_goal_terminates():
    e = CompanionEnv(env(companion={"position": [0.0, 0.0], "goals": [[0.8, 0.0]]}))
    e.reset(seed=0)
    for _ in range(60):
        _, _, terminated, truncated, info = e.step(np.zeros(3, np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["outcome"] is Outcome.REACHED


def test_contact_ends_the_episode():
    e = CompanionEnv(env(end_on_contact=True, drone={"position": [0.0, -1.5, 0.4]}))
    e.reset(seed=0)
    for _ in range(60):
        _, _, terminated, _, info = e.step(np.array([0.0, 0.0, -3.0], np.float32))
        if terminated:
            break
    assert terminated and info["outcome"] is Outcome.COLLISION
    assert info["contact"] & Contact.FLOOR


def test_env_from_a_file(tmp_path):
    path = tmp_path / "k.yaml"
    save_env(env(), path)
    e = CompanionEnv(str(path), layout="vertical")
    obs, _ = e.reset()
    assert obs.shape == (13,)
    assert CompanionEnv()._env_type == "A"  # the default: generated A environments
    with pytest.raises(ValueError, match="either"):
        CompanionEnv(env(), env_type="A")


def test_generated_envs_follow_the_seed(monkeypatch):
    calls = []

    def generate(env_type, index, seed):
        calls.append((env_type, index, seed))
        return env(companion={"position": [0.0, index % 7 * 0.1], "goals": [[6.0, 0.0]]})

    fake = types.ModuleType("nasfm.world.generate")
    fake.generate = generate
    monkeypatch.setitem(sys.modules, "nasfm.world.generate", fake)
    e = CompanionEnv(env_type="A", seed=5)
    first = [e.reset(seed=3)[0], e.reset()[0]]
    again = [e.reset(seed=3)[0], e.reset()[0]]
    np.testing.assert_array_equal(first, again)
    assert [c[1] for c in calls[:2]] == [c[1] for c in calls[2:]]
    assert all(c[0] == "A" and c[2] == 5 for c in calls)
    fixed = CompanionEnv(env_type="A", index=4, seed=5)
    fixed.reset(seed=1)
    assert calls[-1] == ("A", 4, 5)


@pytest.mark.parametrize("env_type", ["L", "Lab"])
def test_generated_envs_pass_the_checker(env_type):
    pytest.importorskip("nasfm.world.generate")
    e = CompanionEnv(env_type=env_type, index=0, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(e.unwrapped)
    obs, _ = e.reset(seed=0)
    for _ in range(30):
        obs, reward, *_ = e.step(np.zeros(3, np.float32))
    assert np.isfinite(obs).all() and 0.0 <= reward <= 1.0
