"""What the drone sensed, recorded (sim/sensed_record.py), stored (episodes/store/sensed.py) and
drawn on the replays (report/replay_sensed.py): an episode flown under ``exact+seen`` holds the
range returns on the one wall there is, the tracks on the one walker; it saves and loads back
bit for bit; a file written before the layer loads; a malformed column is refused in one line;
both replays draw the layer, the 3-D page with a button that hides it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import typer
from typer.testing import CliRunner

from nasfm.cli.replay import replay
from nasfm.control import make_controller
from nasfm.episodes.store import StoreError, load_episode, read_episode_table, save_episode
from nasfm.report import replay_sensed as RS
from nasfm.report.replay_3d import MAX_ANIMATION_FRAMES, replay_figure, replay_html
from nasfm.report.replay_shared import subsample
from nasfm.report.replay_top_down import top_down_figure
from nasfm.sim.conditions import parse_conditions
from nasfm.sim.episode import Ragged
from nasfm.sim.rollout import rollout
from nasfm.sim.sensed_record import HIT_RESOLUTION, SCAN_RECORD_S
from nasfm.world.spec import parse_env
from test_store import SENSED, assert_same_episode, make_episode

DATA = Path(__file__).parent / "data"
# the one wall: its face toward the drone at y = WALL_Y, from x = -1 to 7, 2 m high
WALL_Y = 2.9
ENV = {
    "meta": {"type": "C", "seed": 0, "index": 0},
    "drone": {"position": [0.0, -1.0, 1.2]},
    "companion": {"position": [0.0, 0.0], "goals": [[6.0, 0.0]]},
    "bots": [{"start": [3.0, 1.5], "goal": [-3.0, 1.5], "speed": 0.8}],
    "walls": [{"center": [3.0, WALL_Y + 0.1, 1.0], "size": [8.0, 0.2, 2.0], "yaw": 0.0}],
    "time_limit": 3.0,
}


def _exact_seen():
    """``exact+seen`` with a range sensor without noise or dropouts."""
    cond = parse_conditions(sensing="exact+seen")
    sensor = cond.sensing.range_sensor.model_copy(
        update={"range_sigma": 0.0, "range_sigma_rel": 0.0, "dropout": 0.0}
    )
    sensing = cond.sensing.model_copy(update={"range_sensor": sensor})
    return cond.model_copy(update={"sensing": sensing})


@pytest.fixture(scope="module")
def cond():
    return _exact_seen()


@pytest.fixture(scope="module")
def sensed(cond):
    (ep,) = rollout([parse_env(ENV)], make_controller("asfm"), conditions=cond)
    return ep


def test_an_episode_flown_on_board_records_the_returns_and_the_tracks(sensed, cond):
    layer = sensed.sensed
    assert layer.scanned.shape == (sensed.frames,) and layer.hits.rows == sensed.frames
    scanned = np.flatnonzero(layer.scanned)
    every = round(SCAN_RECORD_S / sensed.dt)
    assert scanned[0] == 0 and (np.diff(scanned) >= every).all() and len(scanned) >= 5
    assert (layer.hits.lengths[scanned] > 0).all() and (
        layer.hits.lengths[~layer.scanned] == 0
    ).all()
    hits = layer.hits.values.astype(np.float64)
    tol = 0.5 * HIT_RESOLUTION + 1e-6
    # every recorded return is on the wall's face (the floor's left out; nothing else is there)
    np.testing.assert_allclose(hits[:, 1], WALL_Y, atol=tol)
    assert (hits[:, 0] >= -1 - tol).all() and (hits[:, 0] <= 7 + tol).all()
    assert (hits[:, 2] >= cond.sensing.memory.ground).all() and (hits[:, 2] <= 2 + tol).all()
    steps = hits / HIT_RESOLUTION  # rounded to the resolution (to float32's precision)
    assert np.abs(steps - np.round(steps)).max() < 1e-3
    # the tracks the controller was shown follow the one walker, once confirmed
    trk = layer.tracks
    shown = np.flatnonzero(trk.lengths)
    assert shown.size > sensed.frames // 2 and (trk.lengths <= 1).all()
    walker = sensed.people_pos[shown, 1]
    assert np.abs(trk.values - walker).max() < 0.3
    assert layer.detections.values.shape[0] >= shown.size  # the walker's and the companion's


def test_the_layer_saves_and_loads_back_equal_and_a_map_episode_has_none(sensed, tmp_path):
    path = tmp_path / "sensed.parquet"
    save_episode(sensed, path)
    back = load_episode(path)
    assert_same_episode(sensed, back)
    assert back.sensed.equals(sensed.sensed) and back.sensed.hits.values.dtype == np.float32
    assert set(SENSED) <= set(read_episode_table(path).column_names)
    (on_map,) = rollout([parse_env(ENV)], make_controller("asfm"), max_steps=5)
    assert on_map.sensed is None
    save_episode(on_map, tmp_path / "map.parquet")
    assert not set(SENSED) & set(read_episode_table(tmp_path / "map.parquet").column_names)
    assert load_episode(tmp_path / "map.parquet").sensed is None


def test_a_layer_that_does_not_fit_its_episode_is_not_written(sensed, tmp_path):
    layer = sensed.sensed
    short = dataclasses.replace(layer, tracks=Ragged.of([np.zeros((1, 2))] * 3, 2))
    with pytest.raises(ValueError, match=r"episode\.sensed\.tracks: 3 rows of \(2,\) points"):
        save_episode(dataclasses.replace(sensed, sensed=short), tmp_path / "x.parquet")
    lying = Ragged(layer.hits.values, layer.hits.offsets + 1)
    with pytest.raises(ValueError, match=r"episode\.sensed\.hits: offsets are not 0"):
        save_episode(dataclasses.replace(sensed, sensed=dataclasses.replace(layer, hits=lying)),
                     tmp_path / "x.parquet")  # fmt: skip
    assert not (tmp_path / "x.parquet").exists()


def test_a_file_written_before_the_layer_loads():
    old = load_episode(DATA / "episode_v1.parquet")
    assert_same_episode(old, make_episode(frames=12))
    assert old.sensed is None


def _rewrite(src: Path, dst: Path, name: str, column) -> Path:
    """``src`` with column ``name`` replaced by ``column`` (None: dropped), written to ``dst``."""
    table = pq.read_table(src)
    i = table.column_names.index(name)
    table = table.remove_column(i) if column is None else table.set_column(i, name, column)
    pq.write_table(table, dst)
    return dst


def _lists(rows, typ=pa.float32()):
    return pa.array(rows, type=pa.list_(typ))


@pytest.mark.parametrize(
    ("name", "make", "reason"),
    [
        ("sensed_hits", lambda ep: _lists([[0.0, np.nan, 1.0]] + [[]] * (ep.frames - 1)),
         "row 0: nan is not a finite value"),
        ("sensed_hits", lambda ep: _lists([[1.0] * 4] + [[]] * (ep.frames - 1)),
         "row 0: 4 values is not a whole number of points of 3"),
        ("sensed_hits", lambda ep: _lists([[]] + [[0.0, 1.0, 1.0]] * (ep.frames - 1)),
         "row 1: hits in a frame not scanned"),
        ("sensed_tracks", lambda ep: None, "missing (the sensed layer has all four)"),
        ("sensed_detections", lambda ep: _lists([["a", "b"]] * ep.frames, pa.string()),
         "expected a list of float"),
        ("sensed_scanned", lambda ep: pa.array([None] * ep.frames, type=pa.bool_()),
         "missing values"),
        ("sensed_detections", lambda ep: pa.array([None] * ep.frames, type=pa.list_(pa.float32())),
         "missing rows"),
    ],
)  # fmt: skip
def test_a_malformed_sensed_column_is_refused_in_one_line(sensed, tmp_path, name, make, reason):
    src = tmp_path / "good.parquet"
    save_episode(sensed, src)
    bad = _rewrite(src, tmp_path / "bad.parquet", name, make(sensed))
    with pytest.raises(StoreError) as exc:
        load_episode(bad)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"{bad}: column {name!r}")
    assert reason in message
    app = typer.Typer()
    app.command("replay")(replay)
    result = CliRunner().invoke(app, [str(bad), "--out", str(tmp_path / "page.html")])
    assert result.exit_code == 1 and result.stderr == f"error: {message}\n"


def test_the_3d_page_draws_the_layer_with_a_toggle(sensed, tmp_path):
    fig = replay_figure(sensed)
    names = [tr.name for tr in fig.data]
    layer_names = [RS.HITS_NAME, RS.DETECTIONS_NAME, RS.TRACKS_NAME]
    ids = [names.index(n) for n in layer_names]
    (toggle,) = [m for m in fig.layout.updatemenus if m.buttons[0].method == "restyle"]
    assert [b.label for b in toggle.buttons] == list(RS.TOGGLE_LABELS)
    assert [(b.args[0], list(b.args[1])) for b in toggle.buttons] == [
        ({"visible": True}, ids),
        ({"visible": False}, ids),
    ]
    # each animation frame carries the latest recorded scan's hits, the frame's tracks
    layer = sensed.sensed
    scanned = np.flatnonzero(layer.scanned)
    for frame in fig.frames:
        t = int(frame.name)
        assert frame.traces[-3:] == tuple(ids)
        hits = layer.hits.row(int(scanned[scanned <= t][-1]))
        hits = hits[subsample(len(hits), RS.MAX_SCAN_POINTS)]
        np.testing.assert_array_equal(frame.data[-3].x, hits[:, 0])
        np.testing.assert_array_equal(frame.data[-3].z, hits[:, 2])
        np.testing.assert_array_equal(frame.data[-1].y, layer.tracks.row(t)[:, 1])
    assert len(fig.frames) <= MAX_ANIMATION_FRAMES
    replay_html(sensed, tmp_path / "page.html")
    page = (tmp_path / "page.html").read_text(encoding="utf-8")
    for text in (*layer_names, *RS.TOGGLE_LABELS):
        assert text in page, text
    plain = replay_figure(dataclasses.replace(sensed, sensed=None))
    assert not set(layer_names) & {tr.name for tr in plain.data}
    assert len(plain.layout.updatemenus) == 1 and len(plain.data) == len(fig.data) - 3


def test_the_top_down_figure_draws_the_returns_detections_and_tracks(sensed):
    ax = top_down_figure(sensed).axes[0]
    labels = ax.get_legend_handles_labels()[1]
    for name in (RS.HITS_NAME, RS.DETECTIONS_NAME, RS.TRACKS_NAME, "bots", "companion"):
        assert name in labels, name
    drawn = [c.get_offsets() for c in ax.collections if len(c.get_offsets())]
    layer = sensed.sensed
    for points in (RS.top_down_hits(sensed), layer.detections.values, layer.tracks.values):
        assert any(np.array_equal(np.asarray(d), points[:, :2]) for d in drawn)
    plain = top_down_figure(dataclasses.replace(sensed, sensed=None)).axes[0]
    assert RS.HITS_NAME not in plain.get_legend_handles_labels()[1]
