"""The vector environment: the same as N single environments, Gymnasium's API, autoreset,
contacts and episode figures in ``info``, determinism."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import nasfm.gym  # noqa: F401  (registers the ids)
from nasfm.config import SimParams
from nasfm.gym import CompanionEnv
from nasfm.gym_vector import CompanionVectorEnv, RewardParams
from nasfm.learn.rl_reward import person_clearance
from nasfm.sim.state import Contact, Outcome, from_specs
from nasfm.world.spec import parse_env

#: Mixed types, padded to other widths (bots, columns, goals); Collision ends on contact.
TYPES = ("Collision", "K", "C", "Collision")


def _env(**kw):
    base = {
        "drone": {"position": [0.0, -1.5, 1.0]},
        "companion": {"position": [0.0, 0.0], "goals": [[0.0, -6.0]]},
        "time_limit": 3.0,
    }
    base.update(kw)
    return parse_env(base)


#: The companion walks into the hovering drone; the drone flies into a column (and ends).
INTO_PERSON = _env()
INTO_COLUMN = _env(
    companion={"position": [0.0, 3.0], "goals": [[6.0, 3.0]]},
    trunks=[{"center": [2.0, -1.5], "radius": 0.3, "height": 3.0}],
    end_on_contact=True,
)


def _actions(steps: int, n: int, seed: int = 5) -> np.ndarray:
    """Random commands with a pull down: the drones touch the floor (Collision's then end)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-3.0, 3.0, size=(steps, n, 3))
    a[..., 2] = np.clip(a[..., 2] - 2.0, -3.0, 3.0)
    return a.astype(np.float32)


def test_equals_single_envs_step_for_step():
    """Observations exactly, the metric term = the single env's reward exactly; the total
    reward recomputed from the single env's contact and the commands; resets alike."""
    n, steps, seed = len(TYPES), 200, 3
    vec = CompanionVectorEnv(n, TYPES, seed=7)
    singles = [CompanionEnv(env_type=t, seed=7) for t in TYPES]
    obs, info = vec.reset(seed=seed)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=seed + i)
        np.testing.assert_array_equal(obs[i], o)
        assert info["env_index"][i] == e.environment.meta.index
    r = vec.reward_params
    prev = np.zeros((n, 3))
    pending = np.zeros(n, dtype=bool)
    resets, touched = 0, False
    for t, act in enumerate(_actions(steps, n)):
        obs, reward, term, trunc, info = vec.step(act)
        for i, e in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this step starts the next episode
                o, _ = e.reset()
                np.testing.assert_array_equal(obs[i], o)
                assert reward[i] == 0.0 and info["autoreset"][i] and not (term[i] or trunc[i])
                assert info["env_index"][i] == e.environment.meta.index
                prev[i] = 0.0
                resets += 1
                continue
            o, rew, te, tr, inf = e.step(act[i])
            np.testing.assert_array_equal(obs[i], o, err_msg=f"env {i}, step {t}")
            assert (te, tr) == (term[i], trunc[i])
            assert info["metric"][i] == rew and info["contact"][i] == inf["contact"]
            bits = int(inf["contact"])
            cost = r.person_cost * bool(bits & Contact.PERSON) + r.obstacle_cost * bool(
                bits & (Contact.OBSTACLE | Contact.FLOOR | Contact.BOUNDS)
            )
            change = np.sum((act[i].astype(np.float64) - prev[i]) ** 2) / 9.0
            assert info["contact_cost"][i] == cost
            touched |= TYPES[i] != "Collision" and cost > 0
            assert info["command_cost"][i] == pytest.approx(r.command_weight * change, rel=1e-12)
            assert reward[i] == pytest.approx(rew - cost - r.command_weight * change, abs=1e-12)
            prev[i] = act[i]
        pending = term | trunc
    assert resets >= 4  # the Collision environments ended on contact and started again
    assert touched  # and the others paid for their contacts


def test_autoreset_next_step_and_episode_stats():
    vec = CompanionVectorEnv(2, specs=[INTO_PERSON, INTO_COLUMN])
    obs0, info = vec.reset(seed=0)
    assert info["autoreset"].all() and (info["env_index"] == -1).all()
    push = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], np.float32)  # hover; fly at the column
    seen = np.zeros(2, dtype=int)
    ended: dict[int, tuple] = {}
    restarts = 0
    pending = np.zeros(2, dtype=bool)
    for _ in range(100):
        obs, reward, term, trunc, info = vec.step(push)
        assert not (term & trunc).any()
        np.testing.assert_array_equal(info["autoreset"], pending)
        for i in np.flatnonzero(pending):  # the step after the end: the first observation
            np.testing.assert_array_equal(obs[i], obs0[i])
            assert reward[i] == 0.0 and info["metric"][i] == 0.0 and info["time"][i] == 0.0
            assert info["contact"][i] == 0 and not (term[i] or trunc[i])
            restarts += 1
        seen |= info["contact"]
        done = term | trunc
        np.testing.assert_array_equal(info["_episode_stats"], done)
        for i in np.flatnonzero(done):
            ended.setdefault(i, ({k: v[i] for k, v in info["episode_stats"].items()}, term[i]))
        pending = done
        if len(ended) == 2 and restarts >= 2:
            break
    assert seen[0] & Contact.PERSON and seen[1] & Contact.OBSTACLE
    (person, term0), (column, term1) = ended[0], ended[1]
    assert person["contacts_person"] >= 1 and person["contacts_obstacle"] == 0
    assert person["outcome"] == Outcome.TIMEOUT and not term0 and person["length"] == 90
    assert column["contacts_obstacle"] == 1 and column["contacts_person"] == 0
    assert column["outcome"] == Outcome.COLLISION and term1 and column["length"] < 90
    assert 0.0 <= person["metric"] <= 1.0 and restarts >= 2


def test_same_step_autoreset():
    vec = CompanionVectorEnv(2, specs=[INTO_PERSON, INTO_COLUMN], autoreset_mode="SameStep")
    assert vec.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    obs0, _ = vec.reset(seed=0)
    push = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], np.float32)
    for _ in range(100):
        obs, reward, term, trunc, info = vec.step(push)
        if term[1]:
            break
    assert term[1] and info["_final_obs"][1] and info["final_obs"][0] is None
    np.testing.assert_array_equal(obs[1], obs0[1])  # already the next episode's first
    assert info["autoreset"][1] and info["time"][1] == 0.0
    final = info["final_info"]
    assert final["contact"][1] & Contact.OBSTACLE and final["outcome"][1] == Outcome.COLLISION
    assert final["episode_stats"]["contacts_obstacle"][1] == 1
    assert not np.array_equal(info["final_obs"][1], obs[1])
    obs, reward, term, trunc, info = vec.step(push)  # flown at once: no NEXT_STEP pause
    assert not info["autoreset"].any() and reward[1] != 0.0


def test_make_vec_and_spaces():
    envs = gymnasium.make_vec(
        "nasfm/Companion-K-v0", num_envs=8, vectorization_mode="vector_entry_point"
    )
    assert isinstance(envs.unwrapped, CompanionVectorEnv) and envs.num_envs == 8
    assert envs.unwrapped.env_types == ("K",) * 8
    assert envs.single_observation_space.shape == (15,) and envs.observation_space.shape == (8, 15)
    assert envs.single_action_space.shape == (3,) and envs.action_space.shape == (8, 3)
    obs, info = envs.reset(seed=1)
    assert envs.observation_space.contains(obs)
    obs, reward, term, trunc, info = envs.step(envs.action_space.sample())
    assert envs.observation_space.contains(obs) and reward.shape == (8,)
    for key in ("metric", "contact_cost", "command_cost", "contact", "outcome", "time"):
        assert info[key].shape == (8,)


class _SingleView(gymnasium.Env):
    """Environment 0 of a vector environment of one, for Gymnasium's single-env checker."""

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.vec = CompanionVectorEnv(1, specs=[INTO_COLUMN])
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed)
        return obs[0], {k: v[0] for k, v in info.items()}

    def step(self, action):
        obs, r, te, tr, info = self.vec.step(np.asarray(action)[None])
        return obs[0], float(r[0]), bool(te[0]), bool(tr[0]), {"metric": info["metric"][0]}


def test_gymnasium_check_env_on_a_single_view():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the advice on unbounded Boxes
        check_env(_SingleView())


def test_determinism_under_a_seed():
    def run(seed):
        vec = CompanionVectorEnv(3, ("Collision", "K", "Collision"), seed=2)
        obs, info = vec.reset(seed=seed)
        out = [obs, info["env_index"]]
        for act in _actions(60, 3):
            obs, reward, *_ = vec.step(act)
            out += [obs, reward]
        return out

    a, b, c = run(4), run(4), run(5)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[1], c[1])  # another seed, other environments


def test_reward_params_and_bad_arguments():
    with pytest.raises(ValueError):
        RewardParams(person_cost=-1.0)
    with pytest.raises(ValueError, match="environments for"):
        CompanionVectorEnv(3, ("K", "C"))
    with pytest.raises(ValueError, match="NEXT_STEP or SAME_STEP"):
        CompanionVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)


def test_nasfm_bench_vector_env_prints_its_figures_as_json():
    import json

    from typer.testing import CliRunner

    from nasfm.cli import app

    result = CliRunner().invoke(app, ["bench", "vector-env", "--batch", "4", "--steps", "2",
                                      "--types", "K", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout.strip().splitlines()[-1])
    (row,) = out["vector"]
    assert row["env_type"] == "K" and row["random"]["env_steps_per_s"] > 0
    assert row["mlp"]["env_steps_per_s"] > 0 and out["sync_vector_env"]["num_envs"] == 8


def test_person_clearance_beside_and_above_the_body():
    people = [{"position": [0.0, 0.0], "goals": [[0.0, -6.0]]}]
    sim = SimParams()
    pp, rc = sim.people, sim.collision_radius
    cases = {  # drone position -> clearance: beside, above the head, over its edge
        (1.0, 0.0, 1.0): 1.0 - pp.radius - rc,
        (0.0, 0.0, 2.5): 2.5 - pp.height - rc,
        (pp.radius + 0.3, 0.0, pp.height + 0.4): 0.5 - rc,
        (1.1, 0.0, 1.0): -rc - (pp.radius - 0.1),  # the person moved 1 m to it: inside
    }
    specs = [_env(drone={"position": list(p)}, companion=people[0]) for p in cases]
    world = from_specs(specs, params=sim)
    moved = world.people_pos.copy()
    moved[3, 0, 0] = 1.0
    world = world.replace(people_pos=moved)
    np.testing.assert_allclose(person_clearance(world, sim), list(cases.values()), atol=1e-12)


def _shaped_run(spec, reward: RewardParams, push):
    """Fly one episode with a constant command; yields (world, reward, term, info)."""
    vec = CompanionVectorEnv(1, specs=[spec], reward=reward)
    vec.reset(seed=0)
    while True:
        _, rew, term, trunc, info = vec.step(np.asarray([push], np.float32))
        assert not info["autoreset"].any()
        yield vec.world, rew[0], term[0], info
        if term[0] or trunc[0]:
            return


def test_safety_shaping_terms_and_the_end_on_person_contact():
    """Proximity costs from the clearances, exact; one onset cost per contact begun; with
    ``end_on_person`` the first frame touching the person ends the episode."""
    r = RewardParams(person_cost=0, obstacle_cost=0, command_weight=0, person_onset_cost=7.0,
                     obstacle_onset_cost=3.0, proximity_cost=2.0, obstacle_proximity_cost=0.5,
                     proximity_margin=0.3)  # fmt: skip
    sim = SimParams()
    rc = sim.collision_radius

    def closeness(c):
        return (1 - np.clip(c / 0.3, 0, 1)) ** 2

    for spec, push in ((INTO_PERSON, [0.0, 0.0, 0.0]), (INTO_COLUMN, [3.0, 0.0, 0.0])):
        onsets, near, onset_frames = 0.0, 0, 0
        for w, reward, term, info in _shaped_run(spec, r, push):  # noqa: B007 (the last)
            d = w.drone_pos[0]
            static = min(np.hypot(d[0] - 2.0, d[1] + 1.5) - 0.3, d[2]) - rc  # column, floor
            expect = 2.0 * closeness(person_clearance(w, sim)[0])
            if spec is INTO_COLUMN:
                expect += 0.5 * closeness(static)
            assert info["proximity_cost"][0] == pytest.approx(expect, abs=1e-9)
            total = info["metric"][0] - info["proximity_cost"][0] - info["onset_cost"][0]
            assert reward == pytest.approx(total, abs=1e-12)
            onsets += info["onset_cost"][0]
            onset_frames += info["onset_cost"][0] > 0
            near += info["proximity_cost"][0] > 1.9
        stats = info["episode_stats"]
        if spec is INTO_COLUMN:  # one contact with the column, ended on it
            assert term and stats["contacts_obstacle"][0] == 1 and onsets == 3.0 and near == 0
        else:  # the person walked into the hovering drone: its contacts, each paid once
            assert onsets == 7.0 * stats["contacts_person"][0] == 7.0 * onset_frames > 0
            assert near > 0
    # with end_on_person the first frame touching the person ends it, its outcome COLLISION
    ending = r.model_copy(update={"end_on_person": True})
    frames = list(_shaped_run(INTO_PERSON, ending, [0.0, 0.0, 0.0]))
    for _, _, term, info in frames:
        assert term == bool(info["contact"][0] & Contact.PERSON)
    _, _, term, info = frames[-1]
    assert term and len(frames) < 90 and info["onset_cost"][0] == 7.0
    assert info["episode_stats"]["outcome"][0] == Outcome.COLLISION
    assert info["outcome"][0] == Outcome.RUNNING  # the world itself goes on
