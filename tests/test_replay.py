"""Replays (nasfm.report.replay) and the ``replay`` command (nasfm.cli.replay)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from nasfm.cli.replay import replay
from nasfm.episodes.store import save_episode
from nasfm.report import meshes
from nasfm.report import replay as rp
from nasfm.report import replay_3d as r3d
from nasfm.report import replay_top_down as td
from test_store import make_episode  # the hand-built episode of the store tests

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ep():
    return make_episode()


def _only(tmp_path, name: str) -> None:
    """The folder holds exactly ``name``: no temporary file left behind."""
    assert [p.name for p in tmp_path.iterdir()] == [name]


# ----------------------------------------------------------------------------- HTML page


def test_html_is_self_contained(tmp_path, ep):
    path = tmp_path / "page.html"
    r3d.replay_html(ep, path)
    _only(tmp_path, "page.html")
    text = path.read_text(encoding="utf-8")
    assert '<script src="http' not in text
    assert "<script src=" not in text  # no external script of any kind
    assert "plotly.js v" in text  # the bundle itself is embedded
    assert "Plotly.newPlot" in text
    names = ("floor", "walls", "trunks", "canopies", "goals", "companion path", "bot paths")
    names += ("drone path", "metric", "drone", "companion", "bots")
    for name in names:
        assert f'"name":"{name}"' in text, name
    assert path.stat().st_size < 8_000_000


def test_figure_traces_and_animation(ep):
    fig = r3d.replay_figure(ep)
    by_name = {tr.name: tr for tr in fig.data}
    assert by_name["walls"].type == "mesh3d"
    assert len(by_name["walls"].x) == 8 and len(by_name["walls"].i) == 12
    assert np.array_equal(np.asarray(by_name["drone path"].line.color), ep.metric)
    assert len(fig.frames) == ep.frames  # a short episode animates every frame
    assert list(fig.layout.sliders[0].steps[-1].args[0]) == [str(ep.frames - 1)]


def test_animation_is_subsampled():
    long = make_episode(frames=1000)
    fig = r3d.replay_figure(long)
    names = [int(f.name) for f in fig.frames]
    assert len(names) <= r3d.MAX_ANIMATION_FRAMES
    assert names[0] == 0 and names[-1] == 999
    assert names == sorted(set(names))


def test_box_mesh_matches_footprint():
    center, size, yaw = (3.0, -3.5, 1.0), (3.0, 0.3, 2.0), 0.4
    verts, tris = meshes.box_mesh(center, size, yaw)
    foot = meshes.footprint(center, size, yaw)
    top = verts[verts[:, 2] > center[2]]
    assert sorted(map(tuple, np.round(top[:, :2], 12))) == sorted(map(tuple, np.round(foot, 12)))
    assert set(np.unique(verts[:, 2])) == {0.0, 2.0}
    # a long side of the box runs along the yaw direction
    edge = foot[1] - foot[0]
    assert math.atan2(edge[1], edge[0]) == pytest.approx(yaw)
    assert np.linalg.norm(edge) == pytest.approx(3.0)
    assert tris.shape == (12, 3) and set(np.unique(tris)) == set(range(8))


def test_cylinder_and_sphere_meshes():
    v, t = meshes.cylinder_mesh((4.5, 2.5), 0.25, 3.0)
    ring = v[v[:, 2] == 0.0]
    assert np.allclose(np.hypot(ring[:, 0] - 4.5, ring[:, 1] - 2.5), 0.25)
    assert v[:, 2].max() == 3.0 and t.max() == len(v) - 1
    v, t = meshes.sphere_mesh((4.5, 2.5, 3.8), 1.2)
    assert np.allclose(np.linalg.norm(v - (4.5, 2.5, 3.8), axis=1), 1.2)
    assert t.max() == len(v) - 1


# ----------------------------------------------------------------------------- top-down figure


def test_png_is_valid(tmp_path, ep):
    path = tmp_path / "top.png"
    td.top_down_png(ep, path)
    _only(tmp_path, "top.png")
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 20_000


@pytest.mark.parametrize(("ext", "head"), [(".svg", b"<?xml"), (".pdf", b"%PDF")])
def test_write_replay_by_extension(tmp_path, ep, ext, head):
    path = tmp_path / f"top{ext}"
    rp.write_replay(ep, path)
    assert path.read_bytes().startswith(head)


def test_write_replay_html(tmp_path, ep):
    rp.write_replay(ep, tmp_path / "page.HTML")
    assert (tmp_path / "page.HTML").read_bytes().startswith(b"<!doctype html>")


def test_write_replay_refuses_unknown_extension(tmp_path, ep):
    path = tmp_path / "replay.gif"
    with pytest.raises(ValueError, match=r"replay\.gif: cannot write a replay as '\.gif'"):
        rp.write_replay(ep, path)
    assert list(tmp_path.iterdir()) == []


def test_bounds_and_no_bots(tmp_path):
    env = {
        "meta": {"type": "Lab"},
        "drone": {"position": [0.5, 0.5, 1.0]},
        "companion": {"position": [1.0, 1.0], "goals": [[4.0, 4.0]]},
        "trunks": [{"center": [2.5, 2.5], "radius": 0.05, "height": 2.5}],
        "bounds": {"min": [0.0, 0.0, 0.0], "max": [5.0, 5.0, 2.5]},
    }
    full = make_episode(frames=20, env=env)
    fields = {f: getattr(full, f) for f in full.__dataclass_fields__}
    ep = type(full)(
        **{**fields, "people_pos": full.people_pos[:, :1], "people_vel": full.people_vel[:, :1]}
    )
    names = {tr.name for tr in r3d.replay_figure(ep).data}
    assert "bounds" in names and "bot paths" not in names and "walls" not in names
    td.top_down_png(ep, tmp_path / "lab.png")
    assert (tmp_path / "lab.png").read_bytes().startswith(PNG_MAGIC)


# ----------------------------------------------------------------------------- CLI


@pytest.fixture
def app() -> typer.Typer:
    app = typer.Typer()
    app.command("replay")(replay)
    return app


def test_cli_writes_html(tmp_path, ep, app):
    episode = tmp_path / "ep.parquet"
    save_episode(ep, episode)
    out = tmp_path / "out" / "page.html"
    result = CliRunner().invoke(app, [str(episode), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text(encoding="utf-8").count("plotly.js v") >= 1
    assert str(out) in result.stdout


def test_cli_missing_episode(tmp_path, app):
    missing = tmp_path / "nope.parquet"
    result = CliRunner().invoke(app, [str(missing), "--out", str(tmp_path / "page.html")])
    assert result.exit_code == 1
    assert result.stderr == f"error: {missing}: no such file\n"
    assert not (tmp_path / "page.html").exists()


def test_cli_corrupted_episode(tmp_path, app):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"\x00garbage" * 40)
    result = CliRunner().invoke(app, [str(bad), "--out", str(tmp_path / "top.png")])
    assert result.exit_code == 1
    assert result.stderr.count("\n") == 1 and "not a Parquet file" in result.stderr


def test_cli_bad_extension(tmp_path, ep, app):
    episode = tmp_path / "ep.parquet"
    save_episode(ep, episode)
    result = CliRunner().invoke(app, [str(episode), "--out", str(tmp_path / "page.txt")])
    assert result.exit_code == 1
    assert "cannot write a replay as '.txt'" in result.stderr
