"""Episodes as ROS 1 bags and ROS 2 bags (rosbag2 in MCAP): export, import, the same episode back;
the commands read from the topic the controller publishes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control import make_controller
from nasfm.deploy.bag import BagError, ns, write_bag
from nasfm.deploy.bag_read import _twist_accel, read_bag
from nasfm.episodes.store import load_episode, save_episode
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate

STATES = ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel")


@pytest.fixture(scope="module")
def episode():
    (ep,) = rollout([generate("D", 0, 0)], make_controller("follow"), max_steps=75)
    # contact bits of every kind, so that their round trip is seen (this flight touches none)
    bits = np.random.default_rng(0).integers(0, 16, ep.frames).astype(np.int8)
    return dataclasses.replace(ep, contact=bits)


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_a_bag_round_trip_gives_the_same_episode_bit_for_bit(episode, tmp_path, suffix):
    assert episode.people_pos.shape[1] > 2 and len(set(episode.contact.tolist())) > 8
    path = write_bag(episode, tmp_path / f"ep{suffix}", start=12.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"ep{suffix}"]  # one file, no leftovers
    back = read_bag(path)
    assert back.env == episode.env and back.controller == episode.controller
    assert back.outcome == episode.outcome and back.frames == episode.frames == 76
    assert back.dt == episode.dt
    np.testing.assert_array_equal(back.time, episode.time)
    np.testing.assert_array_equal(back.contact, episode.contact)
    for name in STATES:
        np.testing.assert_array_equal(getattr(back, name), getattr(episode, name), err_msg=name)
    # every message stamped start + frame * dt, to the nanosecond, header and record time alike
    frames = {ns(12.5 + k * episode.dt) for k in range(episode.frames)}
    with AnyReader([path]) as r:
        for conn, t, raw in r.messages():
            assert t in frames, conn.topic
            msg = r.deserialize(raw, conn.msgtype)
            if hasattr(msg, "header"):
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t


def test_a_ros2_bag_is_one_mcap_file_foxglove_reads(episode, tmp_path):
    path = write_bag(episode, tmp_path / "ep.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        seen = set()
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            seen.add(f"{channel.topic} {schema.name}")
            if channel.topic == "/drone/odom":
                assert decoded.header.frame_id == "world"
        f.seek(0)
        assert [m.name for m in make_reader(f).iter_metadata()] == ["rosbag2"]
    assert "/drone/odom nav_msgs/msg/Odometry" in seen
    assert "/nasfm/markers/static visualization_msgs/msg/MarkerArray" in seen
    assert "/cmd_accel geometry_msgs/msg/AccelStamped" in seen


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_the_import_reads_the_command_the_controller_publishes(episode, tmp_path, suffix):
    """Velocity setpoints (Twist, the controller's default) on a remapped topic come back as
    the accelerations flown for them; a missing command topic is said, a wrong one refused."""
    save_episode(episode, tmp_path / "ep.parquet")
    bag, back = tmp_path / f"ep{suffix}", tmp_path / "back.parquet"
    runner = CliRunner()
    export = ["export", "bag", str(tmp_path / "ep.parquet"), "--out", str(bag)]
    out = runner.invoke(app, [*export, "--command", "velocity", "--cmd-topic", "/drone/cmd_vel"])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["import", "bag", str(bag), "--cmd-topic", "/drone/cmd_vel",
                              "--out", str(back)])  # fmt: skip
    assert out.exit_code == 0, out.output
    read = load_episode(back)
    np.testing.assert_allclose(read.drone_acc, episode.drone_acc, rtol=0, atol=1e-9)
    assert np.abs(episode.drone_acc).max() > 0.5
    np.testing.assert_array_equal(read.drone_pos, episode.drone_pos)
    # no command topic by the default names: zero accelerations, said in one line
    out = runner.invoke(app, ["import", "bag", str(bag), "--out", str(back)])
    assert out.exit_code == 0 and not load_episode(back).drone_acc.any()
    assert f"warning: {bag}: no command topic (/cmd_accel, /cmd_vel;" in out.output
    out = runner.invoke(app, ["import", "bag", str(bag), "--cmd-topic", "/drone/odom",
                              "--out", str(back)])  # fmt: skip
    assert out.exit_code == 1
    assert out.output.startswith(
        f"error: {bag}: /drone/odom: nav_msgs/msg/Odometry is not a command"
    )
    out = runner.invoke(app, ["import", "bag", str(bag), "--cmd-topic", "/x", "--out", str(back)])
    assert out.exit_code == 1 and out.output.startswith(f"error: {bag}: /x: no such topic")


def test_the_cli_exports_and_imports_bags(episode, tmp_path):
    save_episode(episode, tmp_path / "ep.parquet")
    runner = CliRunner()
    for name in ("ep.bag", "ep.mcap"):
        out = runner.invoke(app, ["export", "bag", str(tmp_path / "ep.parquet"), "--out",
                                  str(tmp_path / name)])  # fmt: skip
        assert out.exit_code == 0, out.output
        back = runner.invoke(app, ["import", "bag", str(tmp_path / name), "--out",
                                   str(tmp_path / "back.parquet")])  # fmt: skip
        assert back.exit_code == 0, back.output
        np.testing.assert_array_equal(load_episode(tmp_path / "back.parquet").drone_pos,
                                      episode.drone_pos)  # fmt: skip
    out = runner.invoke(app, ["export", "bag", str(tmp_path / "ep.parquet"), "--out",
                              str(tmp_path / "ep.txt")])  # fmt: skip
    assert (
        out.exit_code == 1 and "a bag is a .bag file (ROS 1) or a .mcap file (ROS 2)" in out.output
    )


@pytest.mark.parametrize(("name", "data", "kind"), [
    ("bad.bag", b"#ROSBAG V2.0\nnot really", "ROS 1"),
    ("bad.mcap", b"\x89MCAP0\r\nnot really", "ROS 2"),
])  # fmt: skip
def test_a_bad_bag_is_one_line(tmp_path, name, data, kind):
    bad = tmp_path / name
    bad.write_bytes(data)
    with pytest.raises(BagError, match=rf"{name}: cannot be read as a {kind} bag") as err:
        read_bag(bad)
    assert "\n" not in str(err.value)
    result = CliRunner().invoke(app, ["import", "bag", str(bad), "--out", str(tmp_path / "x")])
    assert result.exit_code == 1 and result.output.startswith("error: ")


def test_a_body_frame_setpoint_is_turned_by_the_drones_yaw():
    """Twist setpoints are in the body frame: at yaw 90° forward is +y (within ``a_max``)."""
    v_sp = np.array([[1.0, 0.0, 0.0], [0.0, 0.05, 0.0]])
    yaw = np.array([np.pi / 2, 0.0])
    accel = _twist_accel(v_sp, yaw, np.zeros((2, 3)), 1 / 30)
    np.testing.assert_allclose(accel, [[0.0, 3.0, 0.0], [0.0, 1.5, 0.0]], atol=1e-12)
