"""The ASFM baseline controller (SPEC §11, thesis 3.4), its online predictor and its tuner."""

from __future__ import annotations

import math

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from nasfm.config import SimParams
from nasfm.control import make_controller
from nasfm.control.asfm import (
    ASFMController,
    ASFMParams,
    ASFMParamsError,
    OnlinePathPredictor,
    PredictorParams,
    anisotropic_factor,
    asfm_force,
    load_params,
    object_repulsion,
    omega,
    person_repulsion,
    save_params,
    speed_limit,
)
from nasfm.episodes.store import episode_summary
from nasfm.sim.rollout import rollout
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate
from nasfm.world.spec import parse_env
from nasfm.world.splits import split_indices

DT = SimParams().dt  # s, the default time step

P = ASFMParams()


def world_of(env: dict, drone_pos, drone_vel=(0.0, 0.0, 0.0), people_vel=None):
    """A one-environment batch with the drone (and people's velocities) set by hand."""
    world = from_specs([parse_env(env)])
    changes = {
        "drone_pos": np.array([drone_pos], dtype=np.float64),
        "drone_vel": np.array([drone_vel], dtype=np.float64),
    }
    if people_vel is not None:
        changes["people_vel"] = np.array([people_vel], dtype=np.float64)
    return world.replace(**changes)


def alone(**kw) -> dict:
    """A companion at the origin walking to +x, the drone parked far away."""
    env = {
        "drone": {"position": [0.0, -8.0, 2.2]},
        "companion": {"position": [0.0, 0.0], "goals": [[20.0, 0.0]]},
    }
    env.update(kw)
    return env


# ----------------------------------------------------------------------------- anisotropy


def test_anisotropic_factor_known_values():
    lam, xi, h = 0.25, 0.25, 1.8
    assert omega(1.0, lam) == pytest.approx(1.0)  # phi = 0: in front
    assert omega(-1.0, lam) == pytest.approx(lam)  # phi = pi: behind
    assert omega(0.0, lam) == pytest.approx(lam + (1 - lam) / 2)
    assert anisotropic_factor(math.cos(0.0), 1.0, lam, xi, h) == pytest.approx(h + xi)
    assert anisotropic_factor(math.cos(math.pi), 1.0, lam, xi, h) == pytest.approx(
        lam * (h + xi * lam)
    )
    # over the head (theta = pi/2) the factor vanishes; it scales with cos(theta)
    assert anisotropic_factor(1.0, 0.0, lam, xi, h) == pytest.approx(0.0)
    assert anisotropic_factor(1.0, 0.5, lam, xi, h) == pytest.approx(0.5 * (h + xi))
    # lambda = 1 is isotropic: the same in every direction
    cos_phi = np.cos(np.linspace(0, 2 * np.pi, 13))
    iso = anisotropic_factor(cos_phi, 0.8, 1.0, xi, h)
    np.testing.assert_allclose(iso, 0.8 * (h + xi))


def test_person_repulsion_points_away_and_is_stronger_in_front():
    # the companion walks +x at 0.7 m/s; the drone 1 m in front of or behind its centre point
    front = world_of(alone(), (1.0, 0.0, 1.2), people_vel=[[0.7, 0.0]])
    back = world_of(alone(), (-1.0, 0.0, 1.2), people_vel=[[0.7, 0.0]])
    f_front = person_repulsion(front, P)[0]
    f_back = person_repulsion(back, P)[0]
    assert f_front[0] > 0 and f_back[0] < 0  # away from the person
    assert abs(f_front[1]) < 1e-12 and abs(f_front[2]) < 1e-12
    # same distance and elevation: the ratio is psi(0) / psi(pi)
    ratio = (P.h + P.xi) / (P.lam * (P.h + P.xi * P.lam))
    assert f_front[0] / -f_back[0] == pytest.approx(ratio, rel=1e-9)


# ----------------------------------------------------------------------------- obstacles


COLUMN = {"trunks": [{"center": [5.0, 3.0], "radius": 0.4, "height": 6.0}]}


def test_object_repulsion_pushes_away_from_a_column():
    env = alone(**COLUMN)
    for sign in (1.0, -1.0):
        w = world_of(env, (5.0 + sign * 1.0, 3.0, 2.0))
        f = object_repulsion(w, P)[0]
        assert np.sign(f[0]) == sign  # out of the column
        assert abs(f[1]) < 1e-9
        # magnitude: -grad(U0 exp(-d / c)) at d = 0.6 m from the surface, plus the floor's push up
        assert abs(f[0]) == pytest.approx(P.u0 / P.c * math.exp(-0.6 / P.c), rel=1e-6)
        assert f[2] == pytest.approx(P.u0 / P.c * math.exp(-2.0 / P.c), rel=1e-6)
    # farther away the push is weaker
    near = object_repulsion(world_of(env, (5.9, 3.0, 2.0)), P)[0, 0]
    far = object_repulsion(world_of(env, (6.9, 3.0, 2.0)), P)[0, 0]
    assert near > far > 0


def test_the_controller_flies_round_a_column_without_contact():
    env = alone(
        trunks=[{"center": [6.0, 0.9], "radius": 0.5, "height": 6.0}],
        drone={"position": [0.0, 0.8, 2.2]},
        companion={"position": [0.0, 0.0], "goals": [[12.0, 0.0]]},
    )
    (ep,) = rollout([parse_env(env)], ASFMController)
    s = episode_summary(ep)
    assert s["outcome"] == "REACHED"
    assert s["contacts"] == 0
    assert s["mean_metric"] > 0.8


def test_gives_way_to_a_bot_walking_into_it():
    # the drone flies low (1.5 m) beside the companion; a bot walks head-on along its line
    env = alone(
        drone={"position": [0.0, 1.16, 1.5]},
        companion={"position": [0.0, 0.0], "goals": [[12.0, 0.0]]},
        bots=[{"start": [8.0, 1.2], "goal": [-8.0, 1.2], "speed": 1.2}],
    )
    low = ASFMParams(cruise_height=1.5)
    (ep,) = rollout([parse_env(env)], lambda: ASFMController(low))
    assert ep.contacts == 0
    # without the braking of ours the bot runs into it
    unbraked = low.model_copy(update={"brake_gain": 0.0})
    (ep,) = rollout([parse_env(env)], lambda: ASFMController(unbraked))
    assert ep.contacts > 0


def test_target_geometry():
    assert P.lateral_offset(P.cruise_height) == pytest.approx(math.sqrt(1.2**2 - 1.0**2))
    # a target that would lie over the head keeps min_lateral to the side
    assert ASFMParams(cruise_height=2.6).lateral_offset(2.6) == pytest.approx(P.min_lateral)


# ----------------------------------------------------------------------------- speed zones


def test_speed_zones_by_distance_over_omega():
    vel = [[0.7, 0.0]]
    # in front of the walking companion (omega = 1): the zone is the distance itself
    assert speed_limit(world_of(alone(), (0.8, 0.0, 1.2), people_vel=vel), P)[0] == P.v_safety
    assert speed_limit(world_of(alone(), (2.0, 0.0, 1.2), people_vel=vel), P)[0] == P.v_cruise
    assert speed_limit(world_of(alone(), (4.0, 0.0, 1.2), people_vel=vel), P)[0] == P.v_free
    # behind (omega = lambda) a distance is a freer zone: 0.5 / 0.25 = 2 m, 0.8 / 0.25 = 3.2 m
    assert speed_limit(world_of(alone(), (-0.5, 0.0, 1.2), people_vel=vel), P)[0] == P.v_cruise
    assert speed_limit(world_of(alone(), (-0.8, 0.0, 1.2), people_vel=vel), P)[0] == P.v_free


def test_speed_zones_cap_the_speed_near_a_person():
    # the drone flies at 1.05 m/s toward a target beyond the person, 0.76 m in front of its
    # centre point: in the safety zone, where it must slow to v_safety
    w = world_of(alone(), (0.7, 0.0, 1.5), drone_vel=(-1.05, 0.0, 0.0), people_vel=[[0.7, 0.0]])
    assert speed_limit(w, P)[0] == P.v_safety
    far = np.array([[-10.0, 0.0, 1.5]])
    a = asfm_force(w, far, far, P)
    assert np.linalg.norm(w.drone_vel[0] + a[0] * DT) <= P.v_safety + 1e-9
    # far from people the same pull is not capped at v_safety
    w2 = world_of(alone(), (0.0, -8.0, 1.5), drone_vel=(-1.05, 0.0, 0.0))
    a2 = asfm_force(w2, far, far, P)
    assert np.linalg.norm(w2.drone_vel[0] + a2[0] * DT) > P.v_safety


def test_command_is_scaled_within_a_max():
    w = world_of(alone(), (0.0, -8.0, 2.2), drone_vel=(-2.0, 2.0, 0.0))
    t = np.array([[30.0, -30.0, 5.0]])
    a = asfm_force(w, t, t, P)[0]
    assert np.abs(a).max() == pytest.approx(P.a_max)


# ----------------------------------------------------------------------------- the predictor


def straight_walk(start, velocity, frames):
    """(frames, B, 2) positions of walkers at constant velocity."""
    t = np.arange(frames)[:, None, None] * DT
    return np.asarray(start, dtype=float)[None] + t * np.asarray(velocity, dtype=float)[None]


@pytest.mark.parametrize("init", ["constant_velocity", "zero"])
def test_predictor_converges_on_a_straight_walk(init):
    v = np.array([[0.42, 0.56]])  # 0.7 m/s
    walk = straight_walk([[1.0, 2.0]], v, 61)
    pred = OnlinePathPredictor(PredictorParams(init=init))
    for pos in walk:
        disp = pred.update(pos)
    err = np.linalg.norm(disp - v * 1.0)  # the true 1 s displacement is v * 1 s
    assert err < 0.05  # 7 % of the 0.7 m displacement, after 2 s of walking


def test_predictor_is_batched():
    v = np.array([[0.42, 0.56], [-1.0, 0.2]])
    walk = straight_walk([[1.0, 2.0], [-3.0, 0.0]], v, 75)
    both = OnlinePathPredictor()
    singles = [OnlinePathPredictor(), OnlinePathPredictor()]
    for pos in walk:
        out = both.update(pos)
        one = [singles[b].update(pos[b : b + 1])[0] for b in range(2)]
    np.testing.assert_array_equal(out, np.stack(one))  # environments never mix
    np.testing.assert_allclose(out, v * 1.0, atol=0.06)  # each its own walk
    assert np.linalg.norm(out[0] - out[1]) > 1.0


def test_predictor_falls_back_to_constant_velocity_at_the_start():
    pred = OnlinePathPredictor()
    out = pred.update(np.zeros((1, 2)), fallback_velocity=np.array([[0.5, 0.0]]))
    np.testing.assert_allclose(out, [[0.5, 0.0]])


# ----------------------------------------------------------------------------- closed loop


def test_drives_the_drone_from_far_to_the_companion():
    env = alone(drone={"position": [-6.0, 6.0, 1.0]})
    (ep,) = rollout([parse_env(env)], ASFMController, max_steps=300)
    dist = np.linalg.norm(ep.drone_pos - ep.companion_centre, axis=1)
    assert dist[0] > 8.0
    assert dist[150:].max() < 1.6  # in zone B after 5 s, and it stays there
    assert ep.contacts == 0


def test_a_type_test_environments_score_well_without_contact():
    specs = [generate("A", i, 0) for i in split_indices("A", "test", 3)]
    episodes = rollout(specs, ASFMController)
    rows = [episode_summary(ep) for ep in episodes]
    assert np.mean([r["mean_metric"] for r in rows]) > 0.6
    assert sum(r["contacts"] for r in rows) == 0


def test_batch_gives_the_episodes_of_one_by_one():
    specs = [generate("D", i, 0) for i in split_indices("D", "val", 2)]
    batched = rollout(specs, ASFMController, max_steps=120)
    for spec, ep in zip(specs, batched, strict=True):
        (one,) = rollout([spec], ASFMController, max_steps=120)
        np.testing.assert_array_equal(one.drone_pos, ep.drone_pos)


# ----------------------------------------------------------------------------- parameters


def test_params_yaml_round_trip(tmp_path):
    params = ASFMParams(k=1.2345678901234567, lam=0.5, alt_heights=(1.4,),
                        predictor=PredictorParams(lr=0.003, mode="iterate"))  # fmt: skip
    path = tmp_path / "p.yaml"
    save_params(params, path, comment="a test")
    assert path.read_text().startswith("# ")
    assert load_params(path) == params
    # a partial file keeps the defaults
    (tmp_path / "k.yaml").write_text("k: 3.0\n")
    assert load_params(tmp_path / "k.yaml") == ASFMParams(k=3.0)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("k: 1.0\nbogus: 2\n", "bogus: unknown key"),
        ("predictor:\n  lr: -1\n", "predictor.lr:"),
        ("mu_safety: 9.0\n", "mu_safety:"),
    ],
)
def test_params_errors_are_one_line_naming_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ASFMParamsError) as info:
        load_params(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert field in msg


def test_registered_in_the_controller_table(tmp_path):
    assert isinstance(make_controller("asfm"), ASFMController)
    path = tmp_path / "p.yaml"
    save_params(ASFMParams(k=1.5), path)
    assert make_controller(f"asfm:{path}").params.k == 1.5


# ----------------------------------------------------------------------------- tuning


def test_tuner_returns_params_at_least_as_good_as_the_defaults():
    from nasfm.evaluation.tune import score_params, tune_asfm, validation_envs

    best, report = tune_asfm("A", trials=3, seed=0, count=2)
    assert report["val_indices"] == split_indices("A", "val", 2)
    assert len(report["history"]) == 3
    assert report["history"][0]["values"]["k"] == ASFMParams().k  # trial 0 = the defaults
    specs = validation_envs("A", 2)
    assert score_params(best, specs)["objective"] >= score_params(ASFMParams(), specs)["objective"]
    assert report["best"]["objective"] >= report["default"]["objective"]


def test_tune_cli_writes_params_and_prints_scores(tmp_path):
    from nasfm.cli.tune import app as tune_app

    root = typer.Typer()
    root.add_typer(tune_app, name="tune")
    out = tmp_path / "asfm-A.yaml"
    args = ["tune", "asfm", "--type", "A", "--trials", "2", "--count", "1", "--out", str(out)]
    result = CliRunner().invoke(root, [*args, "--quiet"])
    assert result.exit_code == 0, result.output
    assert "before:" in result.output and "after:" in result.output
    assert isinstance(load_params(out), ASFMParams)
    bad = CliRunner().invoke(root, ["tune", "asfm", "--type", "Nope", "--out", str(out)])
    assert bad.exit_code == 1
