"""Real people: import (SDD, CSV), resampling with gaps, scene splits, the predictor choice."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.people.importers import read_csv, read_sdd
from nasfm.people.paths import build_samples, split_scenes, thesis_dataset
from nasfm.people.predictors import (
    CV,
    choose_predictor,
    constant_velocity,
    score_by_scene,
    thesis_predictor,
)
from nasfm.people.tracks import PeopleFileError, load_people, load_recording, resample

SCALES = """\
s1:
   video0:
      scale: 0.05
      certainty: 1.0
s2:
   video3:
      scale: 0.02
      certainty: 1.0
"""


def _sdd_line(tid, x0, y0, frame, lost=0, label="Pedestrian"):
    return f'{tid} {x0} {y0} {x0 + 10} {y0 + 20} {frame} {lost} 0 0 "{label}"'


def _sdd_tree(tmp_path, lines, scene="s1", video="video0"):
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "estimated_scales.yaml").write_text(SCALES)
    folder = tmp_path / scene / video
    folder.mkdir(parents=True)
    f = folder / "annotations.txt"
    f.write_text("\n".join(lines) + "\n")
    return f


def test_sdd_scale_flip_lost_gap_label(tmp_path):
    lines = [_sdd_line(0, 100 + 2 * k, 40 + k, k) for k in range(5)]  # frames 0-4
    lines += [_sdd_line(0, 0, 0, 5, lost=1)]  # lost: dropped, so frame 5 is a gap
    lines += [_sdd_line(0, 200 + k, 60, k) for k in range(6, 9)]  # frames 6-8: a second piece
    lines += [_sdd_line(1, 500 + k, 0, k, label="Biker") for k in range(5)]  # filtered out
    rec = read_sdd(_sdd_tree(tmp_path, lines))
    assert (rec.scene, rec.video, rec.name) == ("s1", "video0", "s1-video0")
    assert rec.pieces == 2
    np.testing.assert_array_equal(rec.frame, [0, 1, 2, 3, 4, 6, 7, 8])
    np.testing.assert_array_equal(rec.piece, [0, 0, 0, 0, 0, 1, 1, 1])
    assert set(rec.person) == {"0"}
    # box centre (x0 + 5, y0 + 10) px times 0.05 m/px, y flipped
    np.testing.assert_allclose(rec.xy[0], [105 * 0.05, -50 * 0.05])
    np.testing.assert_allclose(rec.xy[4], [(108 + 5) * 0.05, -(44 + 10) * 0.05])
    np.testing.assert_allclose(rec.xy[5], [(206 + 5) * 0.05, -70 * 0.05])
    assert rec.info["rows_lost"] == 1 and rec.info["rows_kept"] == 8
    bikes = read_sdd(rec.source, labels=("Biker",))
    assert set(bikes.person) == {"1"} and bikes.pieces == 1


def test_sdd_scale_of_its_video(tmp_path):
    rec = read_sdd(_sdd_tree(tmp_path, [_sdd_line(0, 0, 0, k) for k in range(3)], "s2", "video3"))
    np.testing.assert_allclose(rec.xy[0], [5 * 0.02, -10 * 0.02])


@pytest.mark.parametrize(
    "bad, message",
    [
        ('0 1 2 3 4 5 0 0 "Pedestrian"', "line 3: expected 10 fields, got 9"),
        ('0 1 2 x 4 5 0 0 0 "Pedestrian"', "line 3: field 4 is not a number: 'x'"),
        ('0 1 2 3 4 5 7 0 0 "Pedestrian"', "line 3: lost must be 0 or 1, got 7"),
        ('0 1 2 3 4 5 0 0 0 "Dog"', "line 3: unknown label 'Dog'"),
        (_sdd_line(0, 0, 0, 1), "line 3: person 0 has two samples at 0.0333333 s"),
    ],
)
def test_sdd_malformed_line(tmp_path, bad, message):
    f = _sdd_tree(tmp_path, [_sdd_line(0, 0, 0, 0), _sdd_line(0, 0, 0, 1), bad])
    with pytest.raises(PeopleFileError) as err:
        read_sdd(f)
    assert str(err.value) == f"{f}: {message}"


def test_csv_resample_gap_any_rate(tmp_path):
    # 10 Hz, 1 m/s along x for person a, with a 1-s hole between 0.4 and 1.4 s.
    times = [0.0, 0.1, 0.2, 0.3, 0.4, 1.4, 1.5, 1.6]
    rows = [f"{t},a,{t:.1f},2.0" for t in times] + ["0.0,b,0,0", "0.05,b,0.3,0.3"]
    f = tmp_path / "walk.csv"
    f.write_text("time,id,x,y\n" + "\n".join(rows) + "\n")
    rec = read_csv(f)
    assert rec.scene == "walk" and rec.input_format == "csv"
    a = rec.person == "a"
    # piece 1: ticks 0..12 (0-0.4 s), piece 2: ticks 42..48 (1.4-1.6 s); nothing in the hole
    np.testing.assert_array_equal(rec.frame[a], [*range(0, 13), *range(42, 49)])
    np.testing.assert_allclose(rec.xy[a, 0], rec.frame[a] / 30.0, atol=1e-12)
    np.testing.assert_allclose(rec.xy[a, 1], 2.0)
    # b: 0 and 0.05 s are interpolated onto ticks 0 and 1 (1/30 s)
    b = rec.person == "b"
    np.testing.assert_allclose(rec.xy[b], [[0, 0], [0.2, 0.2]], atol=1e-12)
    assert len({(p, q) for p, q in zip(rec.person, rec.piece, strict=True)}) == rec.pieces == 3


@pytest.mark.parametrize(
    "text, message",
    [
        ("time,id,x\n0,a,1\n", "line 1: no column 'y' (need time, id, x, y)"),
        ("time,id,x,y\n0,a,1,2\n0.1,a,oops,2\n", "line 3: field 3 is not a number: 'oops'"),
        ("time,id,x,y\n0,a,1,2\n0,a,1,3\n", "line 3: person a has two samples at 0 s"),
        ("time,id,x,y\n0,a,1,2\n0.1,a,1\n", "line 3: expected 4 fields, got 3"),
    ],
)
def test_csv_malformed(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(PeopleFileError) as err:
        read_csv(f)
    assert str(err.value) == f"{f}: {message}"


def test_resample_identity_on_the_clock():
    t = np.arange(10) / 30.0
    person, piece, frame, xy = resample(np.zeros(10), t, np.c_[t, -t], max_gap_s=0.05)
    np.testing.assert_array_equal(frame, np.arange(10))
    np.testing.assert_allclose(xy, np.c_[t, -t], atol=1e-12)
    assert (piece == 0).all()


def test_cli_import_roundtrip_and_one_line_error(tmp_path):
    f = _sdd_tree(tmp_path / "sdd", [_sdd_line(0, 2 * k, 0, k) for k in range(40)])
    runner = CliRunner()
    out = tmp_path / "people"
    res = runner.invoke(app, ["people", "import", "--format", "sdd", str(tmp_path / "sdd"),
                              "--out", str(out), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    [rec] = load_people(out)
    assert rec.scene == "s1" and rec.source == str(f) and rec.pieces == 1
    np.testing.assert_array_equal(rec.frame, np.arange(40))
    again = load_recording(out / "s1-video0.parquet")
    np.testing.assert_array_equal(again.xy, rec.xy)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,id,x,y\n0,a,1,2\n0.1,a,zz,2\n")
    res = runner.invoke(app, ["people", "import", "--format", "csv", str(bad), "--out", str(out)])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == [
        f"error: {bad}: line 3: field 3 is not a number: 'zz'"
    ]


def test_split_by_scene():
    scenes = ["a", "b", "c", "d", "e", "f", "a", "b"]
    split = split_scenes(scenes, seed=3)
    assert sorted(split) == ["a", "b", "c", "d", "e", "f"]
    assert sorted(split.values()).count("test") == 2 and list(split.values()).count("val") == 1
    assert split == split_scenes(scenes, seed=3)
    named = split_scenes(scenes, val=["b"], test=["a", "c"])
    assert named == {"a": "test", "b": "val", "c": "test", "d": "train", "e": "train", "f": "train"}
    with pytest.raises(ValueError, match="in both val and test"):
        split_scenes(scenes, val=["a"], test=["a"])
    with pytest.raises(ValueError, match="needs at least 3"):
        split_scenes(["a", "b"])
    # every sample of a scene lands in the split of its scene
    rng = np.random.default_rng(0)
    tracks = [(s, np.cumsum(rng.normal(0, 0.05, (80, 2)), axis=0)) for s in "abcdef"]
    ds = thesis_dataset(build_samples(tracks, stride=5), named)
    names = [ds.sources[i].name for i in ds.source]
    for name, code in zip(names, ds.split, strict=True):
        assert ("train", "val", "test")[code] == named[name]


def _walks(seed, n=30, T=90, noise=0.0):
    """Straight walks at constant velocity, plus position noise (m)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        v = rng.normal(0, 1.2, 2) / 30.0
        xy = np.arange(T)[:, None] * v + rng.normal(0, noise, (T, 2))
        out.append((f"s{k % 3}", xy))
    return out


def test_constant_velocity_is_exact_on_straight_walks():
    s = build_samples(_walks(0))
    scores = score_by_scene([constant_velocity()], s)
    assert scores["all"][CV]["mse"] < 1e-20 and scores["all"][CV]["ade"] < 1e-9


def test_learned_predictor_refused_when_it_does_not_beat_cv():
    from nasfm.learn.models import ModelName, make_model

    s = build_samples(_walks(1, noise=0.01), stride=3)
    ds = thesis_dataset(s, {"s0": "train", "s1": "val", "s2": "test"})
    naive = thesis_predictor(make_model("predictor", ModelName.NAIVE, ds), "real")
    val = s.take(s.scene == "s1")
    table = score_by_scene([constant_velocity(), naive], val)["all"]
    assert table[naive.name]["ratio"] > 1.0  # predicting no motion loses to constant velocity
    choice = choose_predictor({naive.name: table[naive.name]["mse"]}, table[CV]["mse"])
    assert choice.name == CV and "no learned predictor beats constant velocity" in choice.reason
    # the same rule accepts a predictor below the bar, and skips one the controller cannot load
    ok = choose_predictor({"good": 0.5, "rich": 0.1}, 1.0, {"rich": False})
    assert ok.name == "good" and ok.ratio == 0.5 and "rich did better" in ok.reason
    assert choose_predictor({"good": 0.99}, 1.0, margin=0.95).name == CV


def test_heading_frame_points_along_the_walk_and_inverts():
    from nasfm.people.paths import heading_frame, heading_x, heading_y

    rng = np.random.default_rng(2)
    s = build_samples([("a", np.cumsum(rng.normal(0, 0.05, (120, 2)), axis=0))])
    R = heading_frame(s)
    recent = np.einsum("nij,nj->ni", R, -s.past[:, -11])  # the last 10 ticks' motion
    np.testing.assert_allclose(recent[:, 1], 0.0, atol=1e-12)
    assert (recent[:, 0] > 0).all()
    np.testing.assert_allclose(np.einsum("nji,nj->ni", R, heading_y(s)), s.future[:, -1])
    assert heading_x(s).shape == (s.count, 20)


def test_predictors_command_end_to_end(tmp_path, monkeypatch):
    import json

    from nasfm.people import study
    from nasfm.people.tracks import Recording, save_recording

    people = tmp_path / "people"
    for k, (_, xy) in enumerate(_walks(4, n=12, T=100, noise=0.01)):
        n = xy.shape[0]
        rec = Recording(f"walk{k}", f"sc{k % 4}", f"v{k}", "csv", np.full(n, "p"),
                        np.zeros(n, np.int64), np.arange(n), xy)  # fmt: skip
        save_recording(rec, people / f"{rec.name}.parquet")
    sim = [("sim-train", xy) for _, xy in _walks(5, n=6)] + [("sim-val", _walks(6, n=2)[0][1])]
    monkeypatch.setattr(study, "simulated_tracks", lambda *a, **k: sim)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["people", "predictors", "--people", str(people), "--out",
                                   str(out), "--epochs", "2", "--val", "sc1", "--test", "sc2",
                                   "--test", "sc3", "--cross"])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "predictors.json").read_text())
    assert doc["scenes"] == {"sc0": "train", "sc1": "val", "sc2": "test", "sc3": "test"}
    assert set(doc["scores"]["test"]) == {"sc2", "sc3", "all"}
    names = set(doc["scores"]["test"]["all"])
    assert {"cv", "linear (real)", "mlp5 (sim)", "mlp3 (both)", "mlp3 (real-1s)"} <= names
    assert "mlp5 heading (real)" in names
    assert doc["scores"]["test"]["all"]["cv"]["ratio"] == 1.0
    chosen = json.loads((out / "chosen.json").read_text())
    assert chosen["name"] in names and chosen["reason"]
    assert chosen["name"] == "cv" or (out / chosen["file"]).is_file()
    assert sorted(doc["cross"]) == ["sc0", "sc1", "sc2", "sc3"]
    assert doc["cross"]["sc3"]["val_scene"] == "sc0"
    assert "Leave one scene out" in (out / "predictors.md").read_text()


def test_thesis_rows_over_a_longer_window_are_the_increments():
    from nasfm.people.paths import thesis_xy

    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.normal(0, 0.05, (100, 2)), axis=0)
    s = build_samples([("a", xy)])
    X10, Y = thesis_xy(s)
    X30, Y30 = thesis_xy(s, 30)
    np.testing.assert_array_equal(Y, Y30)
    np.testing.assert_allclose(X30[:, -10:], X10, atol=1e-12)
    t = 30  # the first sample's tick: x row 0 holds xy[1..30, 0] - xy[0..29, 0]
    np.testing.assert_allclose(X30[0], np.diff(xy[: t + 1, 0]), atol=1e-12)
    np.testing.assert_allclose(Y[0, 0], xy[t + 30, 0] - xy[t, 0])
