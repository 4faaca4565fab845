"""The step as stages: shared statics, fused = staged, pluggable flight, one dt, one geometry."""

from __future__ import annotations

import numpy as np
import pytest

from nasfm.config import SimParams
from nasfm.control.expert import ExpertController, ExpertParams
from nasfm.episodes.store import episode_summary, load_episode, save_episode
from nasfm.sim.engine import step
from nasfm.sim.flight import FLIGHT_MODELS, FlightModel, FlightState, IdealFlight
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Outcome, from_specs
from nasfm.world.generate import ENV_TYPE_NAMES, generate
from nasfm.world.geometry import (
    clearance,
    nearest,
    nearest_box,
    nearest_sphere,
    nearest_trunk,
    solids_of,
)
from nasfm.world.spec import parse_env

FIELDS = ("step", "drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel",
          "people_target", "goal_index", "wait_left", "done", "outcome", "contact",
          "n_contacts", "contact_frames")  # fmt: skip


class StagedIdeal(FlightModel):
    """The ideal point mass behind another type: the engine takes its staged path."""

    name = "staged-ideal"

    def __init__(self, params: SimParams = SimParams()) -> None:
        self.inner = IdealFlight.of(params)
        self.calls = 0
        self.sizes: list[int] = []  # batch size of every call

    def initial(self, pos, vel):
        return self.inner.initial(pos, vel)

    def integrate(self, state, command, dt, active, wind=None):
        self.calls += 1
        self.sizes.append(state.batch_size)
        return self.inner.integrate(state, command, dt, active, wind)


@pytest.fixture(scope="module")
def mixed():
    return [generate(t, i, 5) for t in ENV_TYPE_NAMES for i in range(2)]


def test_flight_models_are_registered_by_name():
    assert FLIGHT_MODELS["ideal"] is IdealFlight
    assert IdealFlight.of(SimParams(a_max=2.0, v_max=1.5)) == IdealFlight(a_max=2.0, v_max=1.5)


def test_step_passes_the_statics_on_without_copying(mixed):
    world = from_specs(mixed)
    nxt = step(world, np.zeros((world.batch_size, 3)))
    assert nxt.statics is world.statics
    assert nxt.state is not world.state


def test_fused_and_staged_paths_are_bit_identical(mixed):
    rng = np.random.default_rng(0)
    flight = StagedIdeal()
    fused = staged = from_specs(mixed)
    for _ in range(150):
        accel = rng.normal(size=(fused.batch_size, 3)) * 4.0
        fused = step(fused, accel)
        staged = step(staged, accel, flight=flight)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(fused, name), getattr(staged, name), err_msg=name)
    assert flight.calls == 150
    assert fused.n_contacts.sum() > 0 and fused.done.any()


def test_ideal_flight_integrates_like_the_engine():
    flight = IdealFlight(a_max=3.0, v_max=3.0)
    state = flight.initial(np.zeros((2, 3)), np.array([[2.9, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    out = flight.integrate(state, np.array([[5.0, 0.0, 0.0], [1.0, -9.0, 0.0]]), 0.1,
                           np.array([True, False]))  # fmt: skip
    np.testing.assert_allclose(out.vel[0], [3.0, 0.0, 0.0])  # clipped to v_max
    np.testing.assert_allclose(out.pos[0], [0.3, 0.0, 0.0])  # semi-implicit Euler
    np.testing.assert_allclose(out.acc[0], [1.0, 0.0, 0.0])  # realised, not commanded
    np.testing.assert_array_equal(out.pos[1], state.pos[1])  # inactive: unchanged
    assert isinstance(out, FlightState) and out is not state


def test_the_expert_plans_with_the_flight_model_it_is_given():
    spec = generate("A", 0, 0)
    flight = StagedIdeal()
    expert = ExpertController(ExpertParams(samples=8, knots=4, knot_frames=2), flight=flight)
    eps = rollout([spec], expert, max_steps=6, flight=flight)
    # 2 plans in 6 frames (every 3), each flying 8 samples through 4 knots of 2 frames
    assert flight.sizes.count(8) == 2 * 4 * 2
    reference = rollout([spec], ExpertController(ExpertParams(samples=8, knots=4, knot_frames=2)),
                        max_steps=6)  # fmt: skip
    np.testing.assert_array_equal(eps[0].drone_pos, reference[0].drone_pos)


def test_step_refuses_a_world_built_for_another_dt():
    world = from_specs([generate("A", 0, 0)], params=SimParams(dt=1 / 60))
    with pytest.raises(ValueError, match="dt"):
        step(world, np.zeros((1, 3)))


def test_dt_of_the_params_sets_time_episode_length_and_the_metric_time_base(tmp_path):
    spec = parse_env({
        "drone": {"position": [0.0, -1.0, 2.2]},
        "companion": {"position": [0.0, 0.0], "goals": [[40.0, 0.0]]},
        "time_limit": 3.0,
    })  # fmt: skip
    fine, coarse = SimParams(dt=1 / 60), SimParams()
    world = from_specs([spec], params=fine)
    assert world.max_steps[0] == 180 and world.dt == 1 / 60
    for _ in range(90):
        world = step(world, np.zeros((1, 3)), fine)
    assert world.time[0] == pytest.approx(1.5, abs=1e-12)
    ep = rollout([spec], _Hover(), params=fine)[0]
    assert ep.outcome == Outcome.TIMEOUT
    assert ep.frames == 180 + 1  # frames = time_limit / dt, plus the start
    assert ep.dt == 1 / 60 and ep.time[-1] == pytest.approx(3.0, abs=1e-12)
    summary = episode_summary(ep, personal_space_m=1.5)
    assert summary["duration_s"] == pytest.approx(181 / 60)
    # time near the companion counts seconds, not frames
    near = np.linalg.norm(ep.drone_pos - ep.companion_centre, axis=1) < 1.5
    assert 0 < near.sum() < ep.frames
    assert summary["time_in_personal_space_s"] == pytest.approx(near.sum() / 60)
    save_episode(ep, tmp_path / "fine.parquet")
    assert load_episode(tmp_path / "fine.parquet").dt == 1 / 60
    # the same walk at 30 Hz: the companion covers the same ground in the same time
    ref = rollout([spec], _Hover(), params=coarse)[0]
    assert ref.frames == 91
    np.testing.assert_allclose(ep.companion_pos[::2], ref.companion_pos, atol=0.02)


class _Hover:
    name = "hover"

    def reset(self, world):
        pass

    def act(self, world):
        return np.zeros((world.batch_size, 3))


def test_one_geometry_api_over_the_packed_solids(mixed):
    solids = solids_of(mixed)
    rng = np.random.default_rng(1)
    lo = np.array([[s.companion.position[0] - 8, s.companion.position[1] - 8, -0.5] for s in mixed])
    pts = lo[:, None] + rng.uniform(0, 1, (len(mixed), 50, 3)) * np.array([16, 16, 6])
    q, d, n = nearest(solids, pts)
    for b, spec in enumerate(mixed):
        best = pts[b, :, 2].copy()  # the floor
        if spec.bounds is not None:
            inside = np.minimum(pts[b] - spec.bounds.min, np.array(spec.bounds.max) - pts[b])
            best = np.minimum(best, inside.min(axis=1))
        for w in spec.walls:
            best = np.minimum(best, nearest_box(pts[b], w.center, np.array(w.size) / 2, w.yaw)[1])
        for t in spec.trunks:
            best = np.minimum(best, nearest_trunk(pts[b], t.center, t.radius, t.height)[1])
        for c in spec.canopies:
            best = np.minimum(best, nearest_sphere(pts[b], c.center, c.radius)[1])
        np.testing.assert_allclose(d[b], best, atol=1e-12)
    np.testing.assert_allclose(clearance(solids, pts), d, atol=1e-12)
    # the normal points from the nearest point to the point outside, and in reverse inside
    off = np.linalg.norm(pts - q, axis=-1) > 1e-9
    expected = (pts - q) / np.maximum(np.linalg.norm(pts - q, axis=-1, keepdims=True), 1e-12)
    expected *= np.where(d >= 0, 1.0, -1.0)[..., None]
    np.testing.assert_allclose(n[off], expected[off], atol=1e-9)
    np.testing.assert_allclose(np.abs(d[off]), np.linalg.norm(pts - q, axis=-1)[off], atol=1e-9)
