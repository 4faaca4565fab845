"""The privileged MPPI expert: better than the thesis's human expert, and it never collides."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control.expert import ExpertController, _sample_costs
from nasfm.episodes.store import episode_summary
from nasfm.evaluation.evaluate import behaviour
from nasfm.report.reproduce import thesis_closed_loop
from nasfm.sim.flight import FlightModel, FlightState, IdealFlight
from nasfm.sim.rollout import rollout
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate
from nasfm.world.metric import MetricParams, proxemic_score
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


def _reference_costs(expert, world, pts, frames, heading, walking):
    """The per-point terms of the expert's docstring in plain numpy, the barrier excluded."""
    p, m = expert.params, MetricParams()
    comp = expert._future[frames, np.arange(world.batch_size)[:, None], 0]  # (B, K, 2)
    centre = np.concatenate([comp, np.full(comp.shape[:2] + (1,), expert.centre_height)], -1)
    cost = p.w_metric * (1.0 - proxemic_score(centre[:, None], pts, m))
    dist = np.linalg.norm(pts - centre[:, None], axis=-1)
    cost += p.w_distance * np.maximum(0.0, dist - m.d_b)
    rel = pts[..., :2] - comp[:, None]
    cosb = np.einsum("bnkd,bkd->bnk", rel, heading) / np.maximum(np.linalg.norm(rel, axis=-1),
                                                                 1e-9)  # fmt: skip
    cost += p.w_behind * walking[:, None] * np.maximum(0.0, -cosb - 0.35) ** 2
    cost += p.w_height * (pts[..., 2] - p.cruise_height) ** 2
    return cost.sum(axis=2)


def test_the_fused_sample_cost_equals_its_terms_in_numpy():
    """_sample_costs (one kernel for every term) against the terms written out in numpy, on
    points far from every surface and person (no barrier) and near them (barrier > 0)."""
    expert = ExpertController()
    world = from_specs([generate("B", 2, 0), generate("L", 5, 0)])
    expert.reset(world)
    rng = np.random.default_rng(2)
    B, N, K = world.batch_size, 9, 5
    frames = expert._frame(world, (np.arange(K) + 1) * 3)
    heading, speed = expert._heading(world, frames)
    comp = expert._future[frames, np.arange(B)[:, None], 0]
    pts = np.concatenate([comp[:, None] + rng.uniform(-3, 3, (B, N, K, 2)),
                          rng.uniform(1.9, 2.6, (B, N, K, 1))], axis=-1)  # fmt: skip
    p, sim, m = expert.params, expert.sim, MetricParams()
    zones = np.array([m.d_c, m.d_b, m.d_a, m.d_r, expert.centre_height])

    def fused(points, w_obstacle, w_contact):
        terms = np.array([p.w_metric, p.w_distance, p.w_behind, p.w_height, p.cruise_height,
                          w_obstacle, w_contact, sim.collision_radius, p.margin,
                          sim.people.radius, sim.people.height])  # fmt: skip
        out = np.empty((B, N))
        _sample_costs(points, frames, expert._future, world.people_mask, heading, speed > 0.2,
                      world.solids.arrays, zones, terms, out)  # fmt: skip
        return out

    reference = _reference_costs(expert, world, pts, frames, heading, speed > 0.2)
    np.testing.assert_allclose(fused(pts, 0.0, 0.0), reference, rtol=1e-12)
    low = pts.copy()
    low[..., 2] = 0.05  # at the floor: every point pays the barrier and the contact
    barrier = fused(low, p.w_obstacle, p.w_contact) - fused(low, 0.0, 0.0)
    assert np.all(barrier >= K * p.w_contact)


def test_the_rest_cost_is_the_drone_speed_relative_to_a_standing_companion():
    """Per sampled plan: the sum over the knots where the companion stands of the squared
    horizontal speed relative to them, exactly; nothing where they walk."""
    from nasfm.control.expert import ExpertParams

    spec = generate("A", 0, 0)
    expert = ExpertController(ExpertParams(knots=4, knot_frames=3, samples=4))
    world = from_specs([spec])
    expert.reset(world)
    frames = expert._frame(world, (np.arange(4) + 1) * 3)
    expert._future[:] = expert._future[0]  # the companion stands for good
    knot_s = 3 * expert.sim.dt
    start = world.drone_pos[0]
    steps = np.arange(1, 5)[:, None] * knot_s
    still = np.broadcast_to(start, (4, 3))
    moving = start + steps * [1.0, 0.0, 0.0]  # 1 m/s along x
    climbing = start + steps * [0.0, 0.0, 2.0]  # vertical speed is not counted
    pts = np.stack([still, moving, climbing, moving])[None]  # (1, 4 plans, 4 knots, 3)
    standing = np.array([[True, True, True, True]])
    cost = expert._rest_cost(world, pts, frames, standing)
    np.testing.assert_allclose(cost, [[0.0, 4.0, 0.0, 4.0]], atol=1e-9)
    half = expert._rest_cost(world, pts, frames, np.array([[True, True, False, False]]))
    np.testing.assert_allclose(half, [[0.0, 2.0, 0.0, 2.0]], atol=1e-9)


def test_round_a_standing_person_the_rest_cost_keeps_the_expert_in_place():
    """In the Lab the companion waits at its goals; without the rest cost the expert circles
    round them (wait drift over a metre), with it, it stays within a third of that, and its
    metric does not suffer by more than 0.01."""
    from nasfm.control.expert import ExpertParams
    from nasfm.evaluation.robustness import flight_symptoms

    specs = [generate("Lab", i, 0) for i in split_indices("Lab", "test", 3)]
    drift, metric = {}, {}
    for w in (0.0, ExpertParams().w_rest):  # full sampling noise: the rest cost's own effect
        episodes = rollout(specs, ExpertController(ExpertParams(w_rest=w, rest_noise=1.0)))
        drift[w] = np.mean([s["wait_drift_m"] for s in flight_symptoms(episodes)])
        metric[w] = np.mean([episode_summary(ep)["mean_metric"] for ep in episodes])
    assert ExpertParams().w_rest > 0 and drift[0.0] > 0.9
    assert drift[ExpertParams().w_rest] < drift[0.0] / 3
    assert metric[ExpertParams().w_rest] > metric[0.0] - 0.01


def test_quieter_sampling_round_a_standing_person_holds_the_drone_still():
    """The hold test (the companion walks, stands 12 s, walks on; nobody else): with the
    sampling noise at its walking std all the time the expert wanders round its standing person
    (the softmin mean of the samples is noisy and the cost almost flat); at ``rest_noise`` of it
    where the companion stands, it wanders less than half as far, at no cost to its metric."""
    from nasfm.control.expert import ExpertParams
    from nasfm.evaluation.robustness import HOLD_SETTLE_S, flight_symptoms, hold_specs

    specs = hold_specs(range(20000, 20008), 7)
    drift, metric = {}, {}
    for share in (1.0, ExpertParams().rest_noise):
        episodes = rollout(specs, ExpertController(ExpertParams(rest_noise=share)))
        found = flight_symptoms(episodes, settle_s=HOLD_SETTLE_S)
        drift[share] = np.mean([s["wait_drift_m"] for s in found])
        metric[share] = np.mean([episode_summary(ep)["mean_metric"] for ep in episodes])
    quiet = ExpertParams().rest_noise
    assert quiet < 1.0 and drift[1.0] > 0.15
    assert drift[quiet] < drift[1.0] / 2
    assert metric[quiet] > metric[1.0] - 0.005


def test_the_costs_bounded_query_equals_the_nearest_below_its_reach():
    """The row costs ask the static world only for distances below their reach
    (``static_within``): there it is ``static_nearest``'s distance bit for bit, every kind of
    solid, yawed boxes, inside and out; beyond it, some value at or past the reach."""
    from numba import njit

    from nasfm.world.geometry import solids_of, static_nearest, static_within

    @njit
    def both(solids, b, pts, reach):
        out = np.empty((pts.shape[0], 2))
        for i in range(pts.shape[0]):
            x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
            out[i, 0] = static_nearest(solids, b, x, y, z)[3]
            out[i, 1] = static_within(solids, b, x, y, z, reach)
        return out

    specs = [generate(t, i, 5) for t in ("L", "M", "C", "Lab") for i in range(2)]
    packed = solids_of(specs)
    solids = packed.arrays
    rng = np.random.default_rng(3)
    for b in range(len(specs)):
        centres = packed.param[b, : packed.count[b], :3]
        lo, hi = centres.min(axis=0) - 2.0, centres.max(axis=0) + 2.0
        pts = rng.uniform([lo[0], lo[1], -0.2], [hi[0], hi[1], 3.0], size=(20_000, 3))
        for reach in (0.3, 0.8):
            d = both(solids, b, pts, reach)
            below = d[:, 0] < reach
            assert below.sum() > 40 and (~below).sum() > 40
            np.testing.assert_array_equal(d[below, 1], d[below, 0])
            assert np.all(d[~below, 1] >= reach)
