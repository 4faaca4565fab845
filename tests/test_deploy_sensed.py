"""What a deployed controller senses instead of the map: range scans (``sensor_msgs/LaserScan``,
``PointCloud2``) and detected people (``geometry_msgs/PoseArray``) as arrays, each message
checked, into the simulator's local memory and tracker.

The conversions are tested on ROS 2's own message classes (the ``ros2`` extra is part of
``dev``: without it this file fails at import, it does not skip).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import deploy_models
from nasfm.deploy import ros2
from nasfm.deploy.core import ControllerCore, CoreParams
from nasfm.deploy.rosmsg import (
    MAX_POINTS,
    cloud_msg,
    poses_msg,
    read_cloud,
    read_poses,
    read_scan,
)
from nasfm.deploy.sensed import SensedInputs, check_detections, check_returns
from nasfm.learn.modelset import ModelSet
from nasfm.sim.range_sensor import RangeSensorParams, body_directions, scan, yaw_rotation
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate

M = ros2.MSG


def test_a_laserscan_is_its_returns_in_the_body_frame():
    msg = ros2.LaserScan(angle_min=0.0, angle_max=2 * math.pi, angle_increment=math.pi / 2,
                         range_min=0.1, range_max=10.0,
                         ranges=[1.0, 2.0, math.inf, 0.05, math.nan, 11.0])  # fmt: skip
    pts = read_scan(msg)
    assert pts.shape == (6, 3)
    np.testing.assert_allclose(pts[:2], [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], atol=1e-15)
    assert np.isnan(pts[2:]).all()  # inf, below range_min, NaN, beyond range_max: no return
    msg.angle_increment = math.nan
    with pytest.raises(ValueError, match=r"^angle_increment: nan is not finite$"):
        read_scan(msg)


def test_a_point_cloud_round_trip_and_other_layouts():
    pts = np.array([[1.0, -2.0, 0.5], [np.nan, np.nan, np.nan], [3.25, 0.0, -1.0]])
    msg = cloud_msg(M, 12.5, "drone", pts)
    assert (msg.width, msg.point_step, msg.is_dense, msg.header.frame_id) == (3, 12, False, "drone")
    np.testing.assert_array_equal(read_cloud(msg), pts)  # (float32-exact values)
    # big-endian float64 with an extra field first and padding, two rows
    step = 40
    raw = bytearray(step * 4)
    xyz = np.arange(12, dtype=np.float64).reshape(4, 3) * 0.5
    for k, p in enumerate(xyz):
        raw[k * step + 8 : k * step + 32] = p.astype(">f8").tobytes()
    fields = [M.PointField(name="intensity", offset=0, datatype=7, count=1)] + [
        M.PointField(name=n, offset=8 + 8 * i, datatype=8, count=1) for i, n in enumerate("xyz")
    ]
    big = ros2.PointCloud2(height=2, width=2, fields=fields, is_bigendian=True, point_step=step,
                           row_step=2 * step, data=bytes(raw))  # fmt: skip
    np.testing.assert_array_equal(read_cloud(big), xyz)
    big.data = bytes(raw[:-1])
    with pytest.raises(ValueError, match=r"^point_step 40, row_step 80: do not fit 159 bytes"):
        read_cloud(big)
    big.fields = fields[:3]
    with pytest.raises(ValueError, match=r"^fields: no 'z' field$"):
        read_cloud(big)


def test_detected_people_round_trip_as_a_pose_array():
    xy = np.array([[1.5, -2.0], [0.0, 7.25]])
    msg = poses_msg(M, 3.0, "world", xy)
    assert msg.header.frame_id == "world" and len(msg.poses) == 2
    np.testing.assert_array_equal(read_poses(msg), xy)
    assert read_poses(poses_msg(M, 3.0, "world", np.zeros((0, 2)))).shape == (0, 2)


def test_the_checks_of_returns_and_detections():
    pts, fault = check_returns("scan", [[1.0, 0, 0], [np.inf, 0, 0], [60.0, 0, 0]], 50.0)
    assert fault is None and pts[0, 0] == 1.0 and np.isnan(pts[1:]).all()
    assert check_returns("scan", np.zeros((MAX_POINTS + 1, 3)), 50.0)[1].key == "scan: too many"
    assert check_returns("scan", [[1.0, 2.0]], 50.0)[1].key == "scan: not points"
    xy, fault = check_detections("people", [[1.0, 2.0]], 100.0)
    assert fault is None and xy.tolist() == [[1.0, 2.0]]
    assert check_detections("people", [[1.0, np.nan]], 100.0)[1].text == (
        "people: person 0 at (1, nan) is not finite"
    )
    assert check_detections("people", [[0, 0], [300.0, 0]], 100.0)[1].key == (
        "people: out of range"
    )


def _scan_of(env, drone):
    """The simulator's range scan of ``env`` from ``drone`` (3,) m, no noise: body points."""
    world = from_specs([env])
    params = RangeSensorParams(range_sigma=0.0, range_sigma_rel=0.0, dropout=0.0)
    s = scan(params, world.solids, np.array([drone]), yaw_rotation(np.zeros(1)),
             world.noise_key, world.step)  # fmt: skip
    assert body_directions(params).shape[0] == s.body_points().shape[1]
    return s.body_points()[0]


def test_sensed_inputs_remember_the_scan_and_track_the_people():
    env = generate("K", 0, 0)  # one trunk: the drone 1.5 m beside it
    world = from_specs([env])
    (trunk,) = env.trunks
    drone = np.array([trunk.center[0] + 1.5, trunk.center[1], 1.5])
    sensed = SensedInputs()
    assert sensed.names == ("scan", "people") and np.isnan(sensed.stamps).all()
    returns = _scan_of(env, drone)
    assert np.isfinite(returns).all(axis=1).sum() > 10  # the scanner sees the obstacles
    # refusals: a wrong frame, then a good scan, then the same stamp again
    assert sensed.observe_scan(1.0, returns, drone, frame="world").key == "scan: frame"
    assert sensed.observe_scan(1.0, returns, drone, frame="drone") is None
    assert sensed.observe_scan(1.0, returns, drone, frame="drone") is not None
    held = sensed.memory.count[0]
    assert held > 0
    seen = sensed.world(world, 1.0)
    assert seen.solids.count[0] == held and not seen.solids.has_bounds.any()
    cells = seen.solids.param[0, :held, :3]  # every cell holds a return from the trunk's side
    gap = np.linalg.norm(cells[:, :2] - trunk.center, axis=1) - trunk.radius
    assert np.abs(gap).max() <= sensed.sensing.memory.voxel
    # a person 3 m ahead, detected three times, is a confirmed track, predicted to "now"
    companion = world.people_pos[0, 0]
    bot = drone[:2] + np.array([3.0, 0.0])
    for k in range(3):
        t = 1.0 + k / 15
        assert sensed.observe_people(t, [bot + [0.5 * k / 15, 0.0], companion], drone) is None
    assert sensed.observe_people(2.0, [[np.nan, 0.0]], drone).key == "people: not finite"
    seen = sensed.world(world, 1.0 + 2 / 15)
    mask = seen.people_mask[0]
    assert mask[0] and mask[1:].sum() == 1  # the companion's own fix, then one track
    track = seen.people_pos[0, 1:][mask[1:]][0]
    assert np.linalg.norm(track - (bot + [1 / 15, 0.0])) < 0.1
    np.testing.assert_array_equal(seen.people_pos[0, 0], companion)  # (the camera's companion
    # detection is left out: it is the companion)
    assert sensed.stamps.tolist() == [1.0, 1.0 + 2 / 15]


@pytest.fixture(scope="module")
def model_set(tmp_path_factory):
    """Tiny trained models (numpy inference)."""
    return ModelSet.load(deploy_models.train(tmp_path_factory.mktemp("models")), fmt="npz")


def test_the_core_flies_on_sensed_inputs_and_hovers_without_them(model_set):
    """A core whose obstacles are a scan and whose bots are detections: it waits for both,
    flies on them, hovers when either is stale or refused; the bots' odometry is not needed."""
    env = generate("D", 0, 0)
    assert env.bots  # (open ground: the scan sees the floor only, and the memory stays empty)
    world = from_specs([env])
    core = ControllerCore(env, model_set, CoreParams(max_age=0.5), sensed=SensedInputs())
    assert core.people == 1 and core.names == ("drone", "companion", "scan", "people")
    drone, companion = world.drone_pos[0], world.people_pos[0, 0]

    def odometry(t):
        core.observe_drone(t, drone, np.zeros(3))
        core.observe_person(0, t, companion, np.zeros(2))

    odometry(0.0)
    assert core.command(0.0).reason == "waiting for: scan, people"
    assert core.observe_scan(0.0, _scan_of(env, drone), frame="drone") is None
    bots = world.people_pos[0, 1 : 1 + len(env.bots)]
    assert core.observe_people(0.0, bots, frame="world") is None
    cmd = core.command(0.0)
    assert not cmd.hover and np.isfinite(cmd.accel).all() and np.abs(cmd.accel).max() <= 3.0
    np.testing.assert_array_equal(core.stamps, [0.0, 0.0])  # (the odometry's, for sync)
    # the odometry goes on, the scan and the detections do not: hover, the scan said first
    odometry(0.3)
    late = core.command(0.3)
    assert late.hover and late.reason == "stale: scan (0.300 s)"
    assert core.observe_scan(0.3, _scan_of(env, drone), frame="drone") is None
    assert core.command(0.3).reason == "stale: people (0.300 s)"
    # a detection that is not finite: refused, hover until the next good message
    assert core.observe_people(0.3, [[math.nan, 1.0]], frame="world") is not None
    assert core.command(0.3).reason == "people: person 0 at (nan, 1) is not finite"
    assert core.observe_people(0.31, bots, frame="world") is None
    assert not core.command(0.31).hover
    assert "refused: people: person 0 at (nan, 1) is not finite" in core.pop_reports()
