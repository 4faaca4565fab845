"""Episodes as ROS 1 bags: export, import, the same episode back."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control import make_controller
from nasfm.deploy.bag import BagError, read_bag, write_bag
from nasfm.episodes.store import load_episode, save_episode
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate


@pytest.fixture(scope="module")
def episode():
    (ep,) = rollout([generate("D", 0, 0)], make_controller("follow"), max_steps=75)
    return ep


def test_a_bag_round_trip_gives_the_same_episode(episode, tmp_path):
    assert episode.people_pos.shape[1] > 2  # bots too
    path = write_bag(episode, tmp_path / "ep.bag")
    back = read_bag(path)
    assert back.env == episode.env and back.controller == episode.controller
    assert back.outcome == episode.outcome and back.frames == episode.frames == 76
    for name in ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel"):
        np.testing.assert_allclose(getattr(back, name), getattr(episode, name), rtol=0,
                                   atol=1e-6, err_msg=name)  # fmt: skip
    np.testing.assert_array_equal(back.contact, episode.contact)
    np.testing.assert_allclose(back.metric, episode.metric, atol=1e-6)


def test_the_cli_exports_and_imports_bags(episode, tmp_path):
    save_episode(episode, tmp_path / "ep.parquet")
    runner = CliRunner()
    out = runner.invoke(app, ["export", "bag", str(tmp_path / "ep.parquet"), "--out",
                              str(tmp_path / "ep.bag")])  # fmt: skip
    assert out.exit_code == 0, out.output
    back = runner.invoke(app, ["import", "bag", str(tmp_path / "ep.bag"), "--out",
                               str(tmp_path / "back.parquet")])  # fmt: skip
    assert back.exit_code == 0, back.output
    np.testing.assert_allclose(load_episode(tmp_path / "back.parquet").drone_pos,
                               episode.drone_pos, atol=1e-6)  # fmt: skip


def test_a_bad_bag_is_one_line(tmp_path):
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\nnot really")
    with pytest.raises(BagError, match=r"bad\.bag: cannot be read as a ROS 1 bag") as err:
        read_bag(bad)
    assert "\n" not in str(err.value)
    result = CliRunner().invoke(app, ["import", "bag", str(bad), "--out", str(tmp_path / "x")])
    assert result.exit_code == 1 and result.output.startswith("error: ")
