"""The privileged MPPI expert: better than the thesis's human expert, and it never collides."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control.expert import ExpertController
from nasfm.episodes.store import episode_summary
from nasfm.evaluation.evaluate import behaviour
from nasfm.report.reproduce import thesis_closed_loop
from nasfm.sim.flight import FlightModel, FlightState, IdealFlight
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate
from nasfm.world.spec import save_env
from nasfm.world.splits import split_indices

THESIS_EXPERT = thesis_closed_loop()["expert"]


@pytest.mark.parametrize("env_type", ["A", "B", "D", "L", "M", "C", "Lab"])
def test_expert_beats_the_thesis_expert_without_contact(env_type):
    specs = [generate(env_type, i, 0) for i in split_indices(env_type, "test", 3)]
    episodes = rollout(specs, ExpertController())
    rows = [episode_summary(ep) for ep in episodes]
    assert all(r["outcome"] == "REACHED" for r in rows)
    assert sum(r["contacts"] for r in rows) == 0
    assert np.mean([r["mean_metric"] for r in rows]) >= THESIS_EXPERT[env_type]
    if env_type in ("A", "L", "C"):
        # beside or ahead, not behind, while the companion walks
        assert np.mean([behaviour(ep)["frac_behind"] for ep in episodes]) < 0.1


def test_expert_respects_the_limits_and_flies_at_cruise_height():
    (ep,) = rollout([generate("A", 70, 0)], ExpertController())
    assert np.abs(ep.drone_acc).max() <= 3.0 + 1e-9
    assert np.linalg.norm(ep.drone_vel, axis=1).max() <= 3.0 + 1e-9
    z = ep.drone_pos[60:, 2]
    assert 1.9 < np.median(z) < 2.5


def test_expert_is_deterministic():
    spec = generate("D", 65, 0)
    a = rollout([spec], ExpertController())[0]
    b = rollout([spec], ExpertController())[0]
    assert np.array_equal(a.drone_pos, b.drone_pos)


def test_simulate_cli_flies_the_expert(tmp_path):
    env = tmp_path / "k.yaml"
    save_env(generate("K", 85, 0), env)
    out = tmp_path / "ep.parquet"
    args = ["simulate", str(env), "--controller", "expert", "--out", str(out), "--json"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["contacts"] == 0
    assert summary["mean_metric"] > THESIS_EXPERT["L"]
    assert summary["frames"] > 100
    assert out.exists()


def test_simulate_cli_refuses_bad_input(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("drone: {position: [0, 0, 1]}\ncompanion: {position: [0, 0], goals: []}\n")
    result = CliRunner().invoke(app, ["simulate", str(bad)])
    assert result.exit_code == 1
    assert "bad.yaml" in result.stderr and "goals" in result.stderr
    env = tmp_path / "k.yaml"
    save_env(generate("K", 85, 0), env)
    result = CliRunner().invoke(app, ["simulate", str(env), "--controller", "nope"])
    assert result.exit_code == 1
    assert "unknown controller" in result.stderr


def test_expert_episode_does_not_depend_on_its_batch():
    spec = generate("C", 3, 0)
    alone = rollout([spec], ExpertController())[0]
    batched = rollout([generate("A", 71, 0), spec, generate("L", 111, 0)], ExpertController())[1]
    assert np.array_equal(alone.drone_pos, batched.drone_pos)
    assert np.array_equal(alone.drone_acc, batched.drone_acc)


def test_the_fused_plan_rollout_flies_the_same_numbers_as_integrate():
    """IdealFlight.fly_plan (one kernel) equals the generic loop over integrate, bit for bit."""
    rng = np.random.default_rng(3)
    M, K = 57, 6
    state = FlightState(pos=rng.normal(size=(M, 3)), vel=rng.normal(size=(M, 3)) * 2,
                        acc=np.zeros((M, 3)))  # fmt: skip
    plans = rng.normal(size=(M, K, 3)) * 4.0  # beyond a_max: the clip is exercised
    hold = rng.normal(size=(M, 3))
    model = IdealFlight(a_max=3.0, v_max=2.5)
    fused = model.fly_plan(state, plans, hold, 0.9, 3, 1 / 30)
    generic = FlightModel.fly_plan(model, state, plans, hold, 0.9, 3, 1 / 30)
    assert fused.shape == (M, K, 3)
    np.testing.assert_array_equal(fused, generic)
    assert np.abs(np.diff(fused, axis=1)).max() > 0.01  # the plans move the drones
