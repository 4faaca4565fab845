"""The force features (SPEC §5): hand-computed forces, layouts, padding, recorded episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nasfm.config import FeatureParams
from nasfm.control.simple import FollowController
from nasfm.perception.features import (
    GROUPS,
    LAYOUTS,
    companion_force,
    episode_features,
    feature_vector,
    feature_width,
    goal_force,
    obstacle_force,
    person_force,
)
from nasfm.perception.predictor import ConstantVelocityPredictor, PathPredictor
from nasfm.sim.rollout import rollout
from nasfm.sim.state import from_specs
from nasfm.stages import POLICY_STAGES, STAGES
from nasfm.world.spec import parse_env

FP = FeatureParams()
A, B, D = FP.a_obstacle, FP.b_obstacle, FP.d_obstacle
AH, BH, DH = FP.a_person, FP.b_person, FP.d_person
H = FP.centre_height


def env(**kw):
    base = {
        "drone": {"position": [0.0, 0.0, 1.0]},
        "companion": {"position": [30.0, 0.0], "goals": [[32.0, 0.0]]},
    }
    base.update(kw)
    return parse_env(base)


def world_at(spec, drone):
    """The initial batch of one environment, with the drone moved to ``drone`` (3,)."""
    w = from_specs([spec])
    return w.replace(drone_pos=np.asarray(drone, dtype=np.float64).reshape(1, 3))


def f_obj(dist):
    """Magnitude of one object's repulsion at signed distance ``dist``."""
    return A * math.exp((D - dist) / B)


def floor(z):
    return np.array([0.0, 0.0, f_obj(z)])


# ----------------------------------------------------------------------------- obstacle force


def test_floor_only():
    fo = obstacle_force(world_at(env(), [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(fo, [[0.0, 0.0, A * math.exp((D - 1.0) / B)]], rtol=1e-12)


def test_floor_below_ground_still_pushes_up():
    fo = obstacle_force(world_at(env(), [0.0, 0.0, -0.1]))
    np.testing.assert_allclose(fo[0], floor(-0.1), rtol=1e-12)
    assert fo[0, 2] > f_obj(0.0)


@pytest.mark.parametrize("centre, direction", [((2.0, 0.0), (-1.0, 0.0)), ((2.0, 2.0), (-1, -1))])
def test_trunk_beside_the_drone(centre, direction):
    spec = env(trunks=[{"center": list(centre), "radius": 0.5, "height": 6.0}])
    fo = obstacle_force(world_at(spec, [0.0, 0.0, 3.0]))[0]
    dist = math.hypot(*centre) - 0.5
    u = np.array([*direction, 0.0]) / np.linalg.norm(direction)
    np.testing.assert_allclose(fo, f_obj(dist) * u + floor(3.0), rtol=1e-12, atol=1e-15)


def test_yawed_wall():
    yaw = 0.5
    spec = env(
        walls=[{"center": [0.0, 0.0, 2.0], "size": [0.4, 6.0, 4.0], "yaw": yaw}],
        drone={"position": [-3.0, 0.0, 1.0]},
    )
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # the box's local x axis
    drone = np.array([0.0, 0.0, 2.0]) + 1.2 * normal  # 1.0 m from the face
    fo = obstacle_force(world_at(spec, drone))[0]
    np.testing.assert_allclose(fo, f_obj(1.0) * normal + floor(2.0), rtol=1e-12, atol=1e-15)


def test_sphere():
    spec = env(canopies=[{"center": [0.0, 0.0, 3.0], "radius": 1.0}])
    u = np.array([0.6, 0.0, 0.8])
    fo = obstacle_force(world_at(spec, np.array([0.0, 0.0, 3.0]) + 1.5 * u))[0]
    z = 3.0 + 1.5 * 0.8
    np.testing.assert_allclose(fo, f_obj(0.5) * u + floor(z), rtol=1e-12)


def test_sensing_range():
    # surface 5.5 m away: ignored; 4.9 m away: counted
    far = env(trunks=[{"center": [6.0, 0.0], "radius": 0.5, "height": 6.0}])
    near = env(trunks=[{"center": [5.4, 0.0], "radius": 0.5, "height": 6.0}])
    fo_far = obstacle_force(world_at(far, [0.0, 0.0, 3.0]))[0]
    fo_near = obstacle_force(world_at(near, [0.0, 0.0, 3.0]))[0]
    np.testing.assert_array_equal(fo_far, floor(3.0))
    np.testing.assert_allclose(fo_near, floor(3.0) + [-f_obj(4.9), 0.0, 0.0], rtol=1e-12)
    # the floor, too, is sensed only within range
    fo_high = obstacle_force(world_at(env(), [0.0, 0.0, 6.0]))
    np.testing.assert_array_equal(fo_high, np.zeros((1, 3)))
    short = FeatureParams(sensing_range=2.0)
    np.testing.assert_array_equal(obstacle_force(world_at(env(), [0, 0, 3.0]), short), [[0, 0, 0]])


def test_inside_obstacles_points_outward():
    box = env(walls=[{"center": [5.0, 0.0, 2.0], "size": [2.0, 2.0, 2.0]}])
    fo = obstacle_force(world_at(box, [5.7, 0.0, 2.0]))[0]  # 0.3 m deep behind the +x face
    np.testing.assert_allclose(fo, [f_obj(-0.3), 0.0, 0.0] + floor(2.0), rtol=1e-12)
    assert f_obj(-0.3) > f_obj(0.0)  # deeper inside, stronger push

    trunk = env(trunks=[{"center": [5.0, 0.0], "radius": 0.5, "height": 6.0}])
    fo = obstacle_force(world_at(trunk, [5.0, -0.2, 3.0]))[0]
    np.testing.assert_allclose(fo, [0.0, -f_obj(-0.3), 0.0] + floor(3.0), rtol=1e-12)

    sphere = env(canopies=[{"center": [5.0, 0.0, 3.0], "radius": 1.0}])
    fo = obstacle_force(world_at(sphere, [5.0, 0.0, 2.6]))[0]
    np.testing.assert_allclose(fo, [0.0, 0.0, -f_obj(-0.6)] + floor(2.6), rtol=1e-12)


@pytest.mark.parametrize(
    "obstacle, drone, normal",
    [
        (
            {"walls": [{"center": [5.0, 0.0, 2.0], "size": [2.0, 2.0, 2.0]}]},
            [6.0, 0.2, 2.0],
            [1, 0, 0],
        ),
        (
            {"trunks": [{"center": [5.0, 0.0], "radius": 0.5, "height": 6.0}]},
            [4.5, 0, 3.0],
            [-1, 0, 0],
        ),
        ({"canopies": [{"center": [5.0, 0.0, 3.0], "radius": 1.0}]}, [5.0, 0.0, 2.0], [0, 0, -1]),
    ],
)
def test_on_the_surface_uses_the_outward_normal(obstacle, drone, normal):
    fo = obstacle_force(world_at(env(**obstacle), drone))[0]
    expected = f_obj(0.0) * np.array(normal, dtype=float) + floor(drone[2])
    np.testing.assert_allclose(fo, expected, rtol=1e-6, atol=1e-6)


def test_bounds_faces():
    spec = env(
        bounds={"min": [-2.5, -2.5, 0.0], "max": [2.5, 2.5, 2.5]},
        drone={"position": [1.0, 1.0, 1.0]},  # the start only (beside the companion)
        companion={"position": [0.0, 0.0], "goals": [[1.0, 0.0]]},
    )
    fo = obstacle_force(world_at(spec, [2.0, 0.5, 1.0]))[0]
    fx = -f_obj(0.5) + f_obj(4.5)  # +x face 0.5 m away, -x face 4.5 m
    fy = -f_obj(2.0) + f_obj(3.0)
    fz = f_obj(1.0) - f_obj(1.5)  # the floor (the bottom face coincides with it) and the ceiling
    np.testing.assert_allclose(fo, [fx, fy, fz], rtol=1e-12)


# ----------------------------------------------------------------------------- person force


def test_person_force_one_bot():
    spec = env(bots=[{"start": [1.0, 0.0], "goal": [1.0, 8.0]}])
    drone = np.array([1.0, 1.0, 2.2])
    fh = person_force(world_at(spec, drone))[0]
    expected = np.zeros(3)
    for xy in ([1.0, 0.0], [30.0, 0.0]):  # the bot and the (far) companion
        r = drone - [*xy, H]
        n = np.linalg.norm(r)
        expected += AH * math.exp((DH - n) / BH) * r / n
    np.testing.assert_allclose(fh, expected, rtol=1e-12)
    # the bot's own term: toward +y and +z at 45 degrees, magnitude A exp((d - sqrt 2) / B)
    mag = AH * math.exp((DH - math.sqrt(2.0)) / BH)
    np.testing.assert_allclose(fh[1:], [mag / math.sqrt(2.0)] * 2, rtol=1e-9)


def test_bystander_force_is_the_bots_a_horizon_ahead_without_the_companion():
    spec = env(bots=[{"start": [1.0, 0.0], "goal": [1.0, 8.0]}])
    w = world_at(spec, np.array([1.0, 1.5, 2.2]))
    w = w.replace(people_vel=np.array([[[0.3, 0.0], [0.0, 0.5]]]))  # companion, bot
    fb = person_force(w, bystanders_ahead=True)[0]
    # the bot 1 s ahead stands at (1, 0.5): r = (0, 1, 1), the companion is left out
    mag = AH * math.exp((DH - math.sqrt(2.0)) / BH)
    np.testing.assert_allclose(fb, [0.0, mag / math.sqrt(2.0), mag / math.sqrt(2.0)], rtol=1e-12)
    two_s = person_force(w, FeatureParams(horizon=2.0), bystanders_ahead=True)[0]
    n = math.sqrt(1.25)  # the bot 2 s ahead at (1, 1): r = (0, 0.5, 1)
    np.testing.assert_allclose(two_s, AH * math.exp((DH - n) / BH) * np.array([0, 0.5, 1]) / n)
    assert np.all(person_force(world_at(env(), [1.0, 1.0, 2.2]), bystanders_ahead=True) == 0.0)
    # the layout: the thesis's full columns, then F_b; a dataset can be built in it
    from nasfm.learn.datasets import build_policy_dataset
    from nasfm.world.generate import generate

    assert LAYOUTS["full+bystanders"] == (*LAYOUTS["full"], "fb_x", "fb_y", "fb_z")
    x = feature_vector(w, np.array([[2.0, 1.0]]), "full+bystanders")
    np.testing.assert_array_equal(x[:, :15], feature_vector(w, np.array([[2.0, 1.0]]), "full"))
    np.testing.assert_array_equal(x[0, 15:], fb)
    (ep,) = rollout([generate("K", 0, 0, passers_by=True)], FollowController(), max_steps=40)
    full, more = (
        build_policy_dataset("KL", [ep]),
        build_policy_dataset("KL", [ep], layout="full+bystanders"),
    )
    assert more.layout == "full+bystanders" and more.X.shape == (full.samples, 18)
    np.testing.assert_array_equal(more.X[:, :15], full.X)


def test_person_force_at_the_centre_point_is_finite():
    fh = person_force(world_at(env(), [30.0, 0.0, H]))[0]
    assert np.isfinite(fh).all()
    np.testing.assert_allclose(fh, [0.0, 0.0, AH * math.exp(DH / BH)])


# ----------------------------------------------------------------------------- attractive forces


def test_companion_and_goal_force():
    w = world_at(env(), [1.0, 2.0, 2.5])
    np.testing.assert_allclose(companion_force(w), [[29.0, -2.0, H - 2.5]])
    np.testing.assert_allclose(goal_force(w, np.array([[4.0, 5.0]])), [[3.0, 3.0, H - 2.5]])
    with pytest.raises(ValueError, match="predicted_xy"):
        goal_force(w, np.zeros(2))


def test_constant_velocity_predictor():
    w = from_specs([env(), env()])
    w = w.replace(people_vel=np.array([[[0.5, -0.2]], [[0.0, 1.0]]]))
    pred = ConstantVelocityPredictor()
    assert isinstance(pred, PathPredictor)
    pred.reset(w)
    np.testing.assert_allclose(pred.predict(w), [[30.5, -0.2], [30.0, 1.0]])
    np.testing.assert_allclose(ConstantVelocityPredictor(2.0).predict(w), [[31.0, -0.4], [30, 2]])


# ----------------------------------------------------------------------------- layouts


def test_layouts():
    assert feature_width("full") == len(LAYOUTS["full"]) == 15
    assert feature_width("vertical") == len(LAYOUTS["vertical"]) == 13
    layouts = {n: STAGES[n].layout for n in POLICY_STAGES}
    assert layouts == {"AB": "vertical", "D": "vertical", "KL": "full", "Lab": "full"}
    assert GROUPS["full"]["fo"] == slice(9, 12)
    assert GROUPS["vertical"]["fo"] == slice(9, 10)
    for name, cols in LAYOUTS.items():
        for group, sl in GROUPS[name].items():
            assert all(c.startswith(group + "_") for c in cols[sl])

    spec = env(trunks=[{"center": [1.5, 1.0], "radius": 0.3, "height": 4.0}],
               bots=[{"start": [1.0, -1.0], "goal": [1.0, 8.0]}])  # fmt: skip
    w = world_at(spec, [0.3, 0.2, 1.4]).replace(drone_vel=np.array([[0.1, -0.2, 0.3]]))
    pred = np.array([[2.0, 1.0]])
    full = feature_vector(w, pred, "full")
    vert = feature_vector(w, pred, "vertical")
    keep = [LAYOUTS["full"].index(c) for c in LAYOUTS["vertical"]]
    assert [c for c in LAYOUTS["full"] if c not in LAYOUTS["vertical"]] == ["fo_x", "fo_y"]
    np.testing.assert_array_equal(vert, full[:, keep])
    g = GROUPS["full"]
    np.testing.assert_array_equal(full[:, g["fo"]], obstacle_force(w))
    np.testing.assert_array_equal(full[:, g["fh"]], person_force(w))
    np.testing.assert_array_equal(full[:, g["v"]], w.drone_vel)
    assert abs(full[0, g["fo"]][0]) > 0.0  # the trunk is felt horizontally


def test_the_layouts_without_velocity_drop_only_v_and_a_dataset_follows():
    from nasfm.learn.datasets import build_policy_dataset, with_layout
    from nasfm.perception.features import WITHOUT_VELOCITY

    spec = env(trunks=[{"center": [1.5, 1.0], "radius": 0.3, "height": 4.0}])
    w = world_at(spec, [0.3, 0.2, 1.4]).replace(drone_vel=np.array([[0.1, -0.2, 0.3]]))
    pred = np.array([[2.0, 1.0]])
    for thesis, ablation in WITHOUT_VELOCITY.items():
        assert [c for c in LAYOUTS[thesis] if c not in LAYOUTS[ablation]] == ["v_x", "v_y", "v_z"]
        assert feature_width(ablation) == feature_width(thesis) - 3
        keep = [LAYOUTS[thesis].index(c) for c in LAYOUTS[ablation]]
        np.testing.assert_array_equal(feature_vector(w, pred, ablation),
                                      feature_vector(w, pred, thesis)[:, keep])  # fmt: skip
    from nasfm.world.generate import generate

    (ep,) = rollout([generate("K", 0, 0)], FollowController(), max_steps=40)
    data = build_policy_dataset("KL", [ep])
    nov = with_layout(data, WITHOUT_VELOCITY[data.layout])
    assert nov.layout == "full-no-velocity" and nov.X.shape == (data.samples, 12)
    keep = [data.feature_names.index(c) for c in nov.feature_names]
    np.testing.assert_array_equal(nov.X, data.X[:, keep])
    np.testing.assert_array_equal(nov.standardisation.x_std, data.standardisation.x_std[keep])
    np.testing.assert_array_equal(nov.Y, data.Y)
    with pytest.raises(ValueError, match="needs v_x, v_y, v_z"):
        with_layout(nov, "full")


def test_padding_invariance():
    small = env(trunks=[{"center": [2.0, 1.0], "radius": 0.4, "height": 3.0}])
    big = env(
        bots=[{"start": [1.0 + i, -2.0], "goal": [1.0 + i, 3.0]} for i in range(4)],
        walls=[{"center": [3.0, -1.0, 1.0], "size": [1.0, 0.3, 2.0], "yaw": 0.2}] * 3,
        trunks=[{"center": [-2.0, 1.0], "radius": 0.4, "height": 3.0}] * 2,
        canopies=[{"center": [-1.0, -1.0, 3.0], "radius": 0.8}] * 2,
        bounds={"min": [-10.0, -10.0, 0.0], "max": [40.0, 10.0, 5.0]},
    )
    pred = np.array([[1.0, 2.0], [3.0, -1.0]])
    both = feature_vector(from_specs([small, big]), pred)
    np.testing.assert_array_equal(both[:1], feature_vector(from_specs([small]), pred[:1]))
    np.testing.assert_array_equal(both[1:], feature_vector(from_specs([big]), pred[1:]))


# ----------------------------------------------------------------------------- recorded episodes


@pytest.mark.parametrize("layout", ["full", "vertical"])
def test_episode_features_match_per_frame(layout):
    spec = parse_env(
        {
            "drone": {"position": [0.0, -1.5, 2.2]},
            "companion": {"position": [0.0, 0.0], "goals": [[8.0, 0.5]]},
            "bots": [{"start": [3.0, -3.0], "goal": [3.0, 3.0]}],
            "trunks": [{"center": [4.0, -1.5], "radius": 0.4, "height": 5.0}],
        }
    )
    worlds = [from_specs([spec])]
    (ep,) = rollout([spec], FollowController(), max_steps=30, on_step=lambda t, w: worlds.append(w))
    feats = episode_features(ep, layout)
    assert feats.shape == (ep.frames, feature_width(layout)) == (31, feature_width(layout))
    pred = ConstantVelocityPredictor()
    rows = np.concatenate([feature_vector(w, pred.predict(w), layout) for w in worlds])
    np.testing.assert_allclose(feats, rows, rtol=0, atol=1e-12)
    assert np.abs(feats[:, GROUPS[layout]["fh"]]).max() > 0.0
    # an explicit prediction is used as given
    xy = np.zeros((ep.frames, 2))
    g = GROUPS[layout]["fg"]
    np.testing.assert_allclose(episode_features(ep, layout, xy)[:, g], np.c_[xy, np.full(31, H)]
                               - ep.drone_pos)  # fmt: skip
