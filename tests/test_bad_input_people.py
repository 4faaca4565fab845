"""Bad real-people input: names that would escape their output folder, recordings no walker
can make, tracks no person can walk, Real environments cut from bad recordings. Every case
ends in ONE line naming the file, the field and the reason, exit 1, no traceback, nothing
written outside the output folder and nothing half-written."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

from nasfm.config import PeopleParams
from nasfm.learn.datasets import Dataset, Source, Standardisation, save_dataset
from nasfm.people import real
from nasfm.people.importers import read_csv, read_sdd
from nasfm.people.tracks import MAX_GAP_S, Recording, load_recording, save_recording
from nasfm.world.spec import MAX_COORD, parse_env
from test_bad_input import assert_one_line, run

PEOPLE = PeopleParams()


def tree(root: Path) -> list[str]:
    """Every file and folder below ``root``, relative (what a command may not change)."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def walks_csv(n_people: int = 2, seconds: float = 3.0, hz: float = 10.0) -> list[str]:
    """Rows ``time,id,x,y`` of people walking 1.2 m/s along x, 2 m apart."""
    rows = []
    for k in range(int(seconds * hz) + 1):
        t = k / hz
        rows += [f"{t:.3f},p{i},{1.2 * t:.4f},{2.0 * i:.1f}" for i in range(n_people)]
    return rows


def write_csv(path: Path, rows: list[str], header: str = "time,id,x,y") -> Path:
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return path


@pytest.fixture()
def work(tmp_path, monkeypatch):
    """A working folder holding a good CSV, with the output folder two levels down."""
    monkeypatch.chdir(tmp_path)
    write_csv(tmp_path / "good.csv", walks_csv())
    return tmp_path


# ----------------------------------------------------------------------------- 1. escapes

#: names that would leave the folder they are meant for (``{abs}``: an absolute path)
ESCAPES = ["../../victim", "../victim", "..", "sub/../../victim", "a/b", "a\\b", "{abs}", "",
           "v" * 300]  # fmt: skip


@pytest.mark.parametrize("name", ESCAPES)
def test_a_scene_name_never_leaves_the_output_folder(name, work):
    name = name.replace("{abs}", str(work / "abs" / "victim"))
    before = tree(work)
    result = run("people", "import", "-f", "csv", "good.csv", "--scene", name, "-o", "out/x")
    line = assert_one_line(result, "--scene")
    assert "plain name" in line or "longer than" in line
    assert tree(work) == before  # nothing written anywhere, not even the output folder


def test_a_good_scene_name_is_written_inside(work):
    result = run("people", "import", "-f", "csv", "good.csv", "--scene", "plaza", "-o", "out/x")
    assert result.exit_code == 0, result.output
    assert tree(work / "out") == ["x", "x/plaza.parquet"]


def _recording(scene: str, **changes) -> Recording:
    rec = read_csv(write_csv(Path("walk.csv"), walks_csv(seconds=25.0)), scene=scene)
    return Recording(**{**rec.__dict__, **changes})


@pytest.mark.parametrize("scene", ["../../evil", "/tmp/evil", "a/b", "a\\b"])
def test_a_recording_whose_scene_escapes_makes_no_real_environment(scene, work):
    people = work / "people"
    save_recording(_recording(scene), people / "r.parquet")
    before = tree(work)
    result = run("env", "generate", "--type", "Real", "--people", people, "-o", "out/envs")
    assert_one_line(result, str(people / "r.parquet"), "scene", "plain name")
    assert tree(work) == before


def _policy_dataset(stage: str) -> Dataset:
    from nasfm.perception.features import LAYOUTS

    names = tuple(LAYOUTS["vertical"])
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(32, len(names))), rng.normal(size=(32, 3))
    return Dataset("policy", stage, "vertical", names, ("ax", "ay", "az"), X, Y,
                   np.repeat(np.arange(3, dtype=np.int8), [16, 8, 8]),
                   np.zeros(32, dtype=np.int32), Standardisation.fit(X, Y),
                   (Source("A-0.parquet", "0" * 64, "A", 0, "train", 32, 32),))  # fmt: skip


@pytest.mark.parametrize("stage", ["../../evil", "AB/../../evil"])
def test_a_dataset_whose_stage_escapes_trains_nothing(stage, work):
    save_dataset(_policy_dataset(stage), work / "ds.npz")
    before = tree(work)
    result = run("train", "policy", "--dataset", "ds.npz", "--out", "out/models", "--epochs", "1")
    assert_one_line(result, "ds.npz: stage", "plain name")
    assert tree(work) == before


# ----------------------------------------------------------------------------- 2. CSV import


def _edit(row: int, column: str, value: str) -> tuple[list[str], int]:
    """The good rows with one field replaced; returns the rows and the file line of the edit."""
    rows = walks_csv()
    parts = rows[row].split(",")
    parts[["time", "id", "x", "y"].index(column)] = value
    rows[row] = ",".join(parts)
    return rows, row + 2  # the header is line 1


#: (column, value, reason in the line): missing values, non-finite numbers, beyond the scene
FIELD_CASES = [
    *[(c, v, "is missing") for c in ("time", "id", "x", "y") for v in ("", "NA", "null", "None")],
    *[(c, "nan", "is missing") for c in ("time", "x", "y")],
    *[(c, v, "is not a finite number") for c in ("time", "x", "y") for v in ("inf", "-inf")],
    *[(c, v, "lies outside") for c in "xy" for v in ("1e15", "-1e15", f"{MAX_COORD * 1.01:g}")],
    ("time", "-1", "lies outside [0,"),
    ("time", "-0.5", "lies outside [0,"),
    ("time", "1e7", "lies outside [0,"),
    ("id", "i" * 65, "id of 65 characters"),
]


@pytest.mark.parametrize(("column", "value", "reason"), FIELD_CASES)
@pytest.mark.parametrize("row", [0, 17])
def test_a_bad_field_is_one_line_naming_its_line(column, value, reason, row, work):
    rows, line_no = _edit(row, column, value)
    bad = write_csv(work / "bad.csv", rows)
    before = tree(work)
    result = run("people", "import", "-f", "csv", bad, "-o", "out")
    line = assert_one_line(result, f"{bad}: line {line_no}: ", reason)
    assert column in line.split(f"line {line_no}: ")[1]
    assert tree(work) == before


@pytest.mark.parametrize("jump", [2.0, 50.0, 5000.0])
@pytest.mark.parametrize("at", [3, 20])
def test_a_step_faster_than_a_running_person_is_refused(jump, at, work):
    rows = walks_csv(n_people=1)
    t, pid, x, y = rows[at].split(",")
    rows[at] = f"{t},{pid},{float(x) + jump:.4f},{y}"
    bad = write_csv(work / "fast.csv", rows)
    line = assert_one_line(run("people", "import", "-f", "csv", bad, "-o", "out"),
                           f"{bad}: line {at + 2}: person p0 moves", "faster than any person runs",
                           f"{PEOPLE.run_speed:g} m/s")  # fmt: skip
    speed = float(line.split(" m/s:")[0].rsplit(" ", 1)[1])
    assert speed == pytest.approx((jump + 0.12) / 0.1, rel=1e-3)
    assert not (work / "out").exists()


@pytest.mark.parametrize("speed", [5.0, 9.0, 12.0])
def test_a_reversal_no_person_can_make_is_refused(speed, work):
    """At ``speed`` (below a runner's) along +x for 1.5 s, then straight back: no braking."""
    t = np.arange(0, 3.01, 0.1)
    x = np.where(t < 1.5, speed * t, speed * (3.0 - t))
    bad = write_csv(work / "turn.csv", [f"{a:.1f},p,{b:.4f},0" for a, b in zip(t, x, strict=True)])
    line = assert_one_line(run("people", "import", "-f", "csv", bad, "-o", "out"),
                           str(bad), "person p changes velocity by",
                           "more than any person accelerates")  # fmt: skip
    assert f"{2 * speed:.4g} m/s" in line
    assert not (work / "out").exists()


@pytest.mark.parametrize("sigma", [0.0, 0.02, 0.05])
def test_a_real_walk_and_a_sprint_with_sensor_noise_are_accepted(sigma, work):
    """The limits refuse no person: a 1.4 m/s walk with turns and a sprint's start (4 m/s² up
    to 10 m/s), both at 30 Hz with centimetres of noise."""
    rng = np.random.default_rng(7)
    t = np.arange(0, 20, 1 / 30)
    walk = np.c_[1.4 * t, 2.0 * np.sin(0.3 * t)]
    sprint = np.c_[np.where(t < 2.5, 2.0 * t**2, 12.5 + 10.0 * (t - 2.5)), np.full_like(t, 5.0)]
    rows = []
    for pid, xy in (("w", walk), ("s", sprint)):
        xy = xy + rng.normal(0.0, sigma, xy.shape)
        rows += [f"{a:.5f},{pid},{b:.4f},{c:.4f}" for a, (b, c) in zip(t, xy, strict=True)]
    result = run("people", "import", "-f", "csv", write_csv(work / "ok.csv", rows), "-o", "out")
    assert result.exit_code == 0, result.output
    assert load_recording(work / "out" / "ok.parquet").pieces == 2


@pytest.mark.parametrize("text", ["time,id,x,y\n", "time,id,x,y\n\n\n", "time,id,x,y"])
def test_a_csv_with_only_a_header_is_one_line(text, work):
    (work / "empty.csv").write_text(text)
    assert_one_line(run("people", "import", "-f", "csv", "empty.csv", "-o", "out"),
                    "empty.csv: no samples: only a header")  # fmt: skip
    assert not (work / "out").exists()


@pytest.mark.parametrize("gap", [1e6, 1e3, 3.0])
def test_samples_further_apart_than_the_largest_gap_make_no_piece(gap, work):
    """The 35-byte file with a 10^6 s gap: two lone samples, not 3e7 interpolated ticks."""
    bad = work / "gap.csv"
    bad.write_text(f"time,id,x,y\n0,a,0,0\n{gap:g},a,1,1\n")
    result = run("people", "import", "-f", "csv", bad, "-o", "out")
    line = assert_one_line(result, f"{bad}: no person is recorded long enough", "nothing to import")
    assert f"over {MAX_GAP_S:g} s" in line
    assert not (work / "out").exists()


@pytest.mark.parametrize("value", ["nan", "0", "-1", "inf", f"{MAX_GAP_S * 1.25:g}", "1e6"])
def test_a_max_gap_out_of_range_is_one_line(value, work):
    assert_one_line(run("people", "import", "-f", "csv", "good.csv", "--max-gap", value, "-o",
                        "out"), "--max-gap", f"is not a gap in (0, {MAX_GAP_S:g}] s")  # fmt: skip
    assert not (work / "out").exists()


@pytest.mark.parametrize("hole", [0.6, 1.0, 1.9])
def test_a_gap_longer_than_max_gap_splits_the_walk(hole, work):
    """Samples at 10 Hz with a hole: two pieces, no tick inside the hole, none interpolated."""
    t = np.r_[np.arange(0, 1.01, 0.1), 1.0 + hole + np.arange(0, 1.01, 0.1)]
    rows = [f"{a:.2f},a,{1.0 * a:.4f},0" for a in t]
    f = write_csv(work / "hole.csv", rows)
    result = run("people", "import", "-f", "csv", f, "--max-gap", "0.5", "-o", "out")
    assert result.exit_code == 0, result.output
    rec = load_recording(work / "out" / "hole.parquet")
    assert rec.pieces == 2
    ticks = rec.frame / 30.0
    assert not ((ticks > 1.0 + 1e-9) & (ticks < 1.0 + hole - 1e-9)).any()
    np.testing.assert_allclose(rec.xy[:, 0], ticks, atol=1e-9)


def _peak_bytes(call) -> int:
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_is_bounded_by_what_the_file_holds(work):
    """A 34-byte file that claims 10^6 s, and one of sparse samples just inside the largest
    gap: the peak is bounded by the samples, not by the time they claim to span."""
    read_csv(work / "good.csv")  # first use: the readers' one-time set-up is not measured
    claim = work / "claim.csv"
    claim.write_text("time,id,x,y\n0,a,0,0\n1000000,a,1,1\n")
    assert claim.stat().st_size == 34
    assert _peak_bytes(lambda: read_csv(claim)) < 1_000_000  # was 2.2 GB
    step = 0.95 * MAX_GAP_S
    rows = [f"{k * step:.3f},a,{0.5 * k * step:.3f},0" for k in range(200)]
    sparse = write_csv(work / "sparse.csv", rows)
    rec = read_csv(sparse)
    assert rec.pieces == 1 and rec.frame.size <= 200 * MAX_GAP_S * 30 + 1
    assert _peak_bytes(lambda: read_csv(sparse)) < 200 * MAX_GAP_S * 30 * 200


# ----------------------------------------------------------------------------- 2. SDD import

SCALES = "s1:\n  video0:\n    scale: {scale}\n    certainty: 1.0\n"


def _sdd(root: Path, lines: list[str], scale: str = "0.05") -> Path:
    root.mkdir()
    (root / "estimated_scales.yaml").write_text(SCALES.format(scale=scale))
    folder = root / "s1" / "video0"
    folder.mkdir(parents=True)
    (folder / "annotations.txt").write_text("".join(line + "\n" for line in lines))
    return folder / "annotations.txt"


def _box(tid, x, frame, y=40, lost=0):
    return f'{tid} {x} {y} {x + 10} {y + 20} {frame} {lost} 0 0 "Pedestrian"'


GOOD_SDD = [_box(0, 100 + k, k) for k in range(30)] + [_box(1, 300 - k, k) for k in range(30)]

#: name -> (line appended to the good ones (its line number: 61), the reason in the line)
SDD_CASES = {
    "na-id": ('NA 1 2 3 4 31 0 0 0 "Pedestrian"', "line 61: id is missing"),
    "null-frame": ('0 1 2 3 4 null 0 0 0 "Pedestrian"', "line 61: frame is missing"),
    "nan-x": ('0 NaN 2 3 4 31 0 0 0 "Pedestrian"', "line 61: xmin is missing"),
    "float-frame": ('0 1 2 3 4 3.5 0 0 0 "Pedestrian"', "line 61: field 6 is not an integer"),
    "inf-x": ('0 inf 2 3 4 31 0 0 0 "Pedestrian"', "line 61: field 2 is not an integer"),
    "negative-frame": (_box(2, 5, -3), "line 61: frame -3 lies outside [0,"),
    "huge-frame": (_box(2, 5, 10**12), "line 61: frame 1e+12 lies outside [0,"),
    "px-1e15": (_box(2, 10**15, 5), "line 61: x (the box centre at 0.05 m/px) 5e+13 m"),
    "py-1e15": (_box(2, 5, 5, y=10**15), "line 61: y (the box centre at 0.05 m/px) -5e+13 m"),
    "jump": (_box(0, 100 + 30 + 5000, 30), "line 61: person 0 moves 250.1 m in 0.03333 s"),
}


def test_a_box_that_jumps_cuts_its_walk_where_asked_and_nothing_is_interpolated(work):
    """An id swap: person 0's box jumps 249 m between two frames. Refused by default; with
    ``split_jumps`` the walk is cut there, as at a gap: two pieces, each the boxes' centres."""
    after = [_box(0, 5100 + k, 30 + k) for k in range(30)]
    f = _sdd(work / "sdd", GOOD_SDD + after)
    with pytest.raises(ValueError, match="line 61: person 0 moves 248.6 m"):
        read_sdd(f)
    rec = read_sdd(f, split_jumps=True)
    assert rec.info["cut_at_jumps"] == 1
    mine = rec.person == "0"
    assert sorted(set(rec.piece[mine])) == [0, 1] and rec.pieces == 3  # person 1: one piece
    for p, x0, frames in ((0, 100, range(0, 30)), (1, 5100, range(30, 60))):
        sel = mine & (rec.piece == p)
        assert list(rec.frame[sel]) == list(frames)  # no tick across the jump
        np.testing.assert_allclose(rec.xy[sel, 0], (x0 + 5 + np.arange(30)) * 0.05, atol=1e-9)
    out = run("people", "import", "-f", "sdd", str(work / "sdd"), "-o", "out", "--split-jumps")
    assert out.exit_code == 0, out.output


@pytest.mark.parametrize("case", sorted(SDD_CASES))
def test_a_bad_sdd_annotation_is_one_line(case, work):
    extra, reason = SDD_CASES[case]
    f = _sdd(work / "sdd", GOOD_SDD + [extra])
    before = tree(work)
    assert_one_line(run("people", "import", "-f", "sdd", work / "sdd", "-o", "out"),
                    f"{f}: {reason}")  # fmt: skip
    assert tree(work) == before


@pytest.mark.parametrize("scale", [".nan", "0", "-0.05", "-.inf", ".inf"])
def test_a_scale_that_is_not_a_positive_number_is_one_line(scale, work):
    _sdd(work / "sdd", GOOD_SDD, scale=scale)
    assert_one_line(run("people", "import", "-f", "sdd", work / "sdd", "-o", "out"),
                    str(work / "sdd" / "estimated_scales.yaml"), "s1.video0.scale",
                    "is not a positive number of m per pixel")  # fmt: skip
    assert not (work / "out").exists()


def test_an_empty_sdd_file_is_one_line(work):
    f = _sdd(work / "sdd", [])
    assert_one_line(run("people", "import", "-f", "sdd", work / "sdd", "-o", "out"),
                    f"{f}: no annotations")  # fmt: skip


def test_a_video_without_a_piece_is_skipped_with_a_warning_beside_good_ones(work):
    _sdd(work / "sdd", GOOD_SDD)
    bikes = work / "sdd" / "s1" / "video1"
    bikes.mkdir()
    (bikes / "annotations.txt").write_text(_box(0, 5, 0).replace("Pedestrian", "Biker") + "\n")
    (work / "sdd" / "estimated_scales.yaml").write_text(
        SCALES.format(scale="0.05") + "  video1:\n    scale: 0.05\n    certainty: 1.0\n"
    )
    result = run("people", "import", "-f", "sdd", work / "sdd", "-o", "out")
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines() == [
        f"warning: {bikes / 'annotations.txt'}: no person is recorded long enough for a piece "
        f"(gaps: over {1.5 / 30:g} s): skipped"
    ]
    assert tree(work / "out") == ["s1-video0.parquet"]


# ----------------------------------------------------------------------------- 3. tracks


def _tracked_env(times, positions, goals=None, bot=None) -> dict:
    positions = [list(map(float, p)) for p in positions]
    env = {
        "meta": {"type": "Real", "name": "tracked"},
        "drone": {"position": [positions[0][0], positions[0][1] - 1.6, 2.3]},
        "companion": {"position": positions[0], "goals": goals or [positions[-1]],
                      "track": {"times": [float(t) for t in times], "positions": positions}},
        "time_limit": 20.0,
    }  # fmt: skip
    if bot is not None:
        env["bots"] = [bot]
    return env


def _walk(seconds=3.0, hz=30.0, speed=1.2):
    t = np.arange(0, seconds + 1e-9, 1 / hz)
    return t, np.c_[speed * t, np.zeros_like(t)]


def _jump(size: float, at: int, hz: float = 30.0):
    t, xy = _walk(hz=hz)
    xy[:, 0] -= 5000.0  # well inside the scene's ±10 km after a 9999-m jump
    xy[at:, 0] += size  # one step of ``size`` m within 1/hz s
    return t, xy


#: name -> (environment, the field in the line, the reason in the line)
TRACK_CASES = {
    **{
        f"jump-{s:g}m-at-{k}": (
            _tracked_env(*_jump(s, k)),
            f"track.positions[{k}]",
            "faster than any person runs",
        )
        for s in (1.0, 50.0, 9999.0)
        for k in (1, 40)
    },
    "5km-in-1s": (
        _tracked_env([0.0, 1.0, 2.0], [[0, 0], [5000, 0], [5001, 0]]),
        "track.positions[1]",
        "5000 m/s",
    ),
    "12.6-m/s": (
        _tracked_env([0.0, 1.0], [[0, 0], [12.6, 0]]),
        "track.positions[1]",
        "faster than any person runs",
    ),
    **{
        f"reversal-{v:g}": (
            _tracked_env([0, 1.5, 3.0], [[0, 0], [1.5 * v, 0], [0, 0]]),
            "track.positions",
            "more than any person accelerates",
        )
        for v in (8.0, 12.0)
    },
    **{
        f"last-goal-{d:g}m-off": (
            _tracked_env(*_walk(), goals=[[3.6 + d, 0.0]]),
            "goals[0]",
            "from where the track ends",
        )
        for d in (700.0, 5.0, 0.6)
    },
    "middle-goal-off": (
        _tracked_env(*_walk(), goals=[[1.0, 5.0], [3.6, 0.0]]),
        "goals[0]",
        "5 m from the track",
    ),
    "bot-goal-off": (
        _tracked_env(
            *_walk(),
            bot={
                "start": [0.0, 4.0],
                "goal": [700.0, 4.0],
                "track": {"times": [0.0, 3.0], "positions": [[0.0, 4.0], [3.0, 4.0]]},
            },
        ),
        "bots[0]",
        "goal: (700.0, 4.0) is 697 m from where the track ends",
    ),
}


@pytest.mark.parametrize("case", sorted(TRACK_CASES))
def test_a_track_no_person_can_walk_is_one_line(case, tmp_path):
    env, field, reason = TRACK_CASES[case]
    path = tmp_path / "track.yaml"
    path.write_text(yaml.safe_dump(json.loads(json.dumps(env))))  # no YAML aliases
    line = assert_one_line(run("env", "validate", path), str(path), field, reason)
    assert line.startswith(str(path))
    out = tmp_path / "ep.parquet"
    assert_one_line(run("simulate", path, "--out", out, "--max-steps", "2"), field, reason)
    assert tree(tmp_path) == ["track.yaml"]


def test_the_goal_that_ends_a_walk_is_reached_and_one_700_m_away_is_refused():
    t, xy = _walk()
    good = parse_env(_tracked_env(t, xy, goals=[[3.6, 0.3]]))  # within the goal radius
    assert good.companion.goals == [(3.6, 0.3)]
    with pytest.raises(ValueError, match="700 m from where the track ends"):
        parse_env(_tracked_env(t, xy, goals=[[703.6, 0.0]]))


# ----------------------------------------------------------------------------- Real


def _people(work: Path, rec: Recording) -> Path:
    folder = work / "people"
    save_recording(rec, folder / f"{rec.name}.parquet")
    return folder


#: (column, row, value, reason) of a recording's Parquet file changed on disk
RECORDING_CASES = [
    ("x", 5, float("nan"), "column 'x' row 5: nan is not a finite position"),
    ("y", 400, float("inf"), "column 'y' row 400: inf is not a finite position"),
    ("x", 0, 1e9, "column 'x' row 0: 1e+09 is not a finite position within"),
    ("frame", 0, -3, "column 'frame' row 0: a negative tick"),
    ("frame", 10, 5, "column 'frame' row 10: the ticks of one piece must be consecutive"),
    ("piece", 0, 3, "column 'piece' row 0: pieces must be numbered 0, 1, ... in order"),
    ("x", 100, 500.0, "row 100: a person moves"),
]


@pytest.mark.parametrize(("column", "row", "value", "reason"), RECORDING_CASES)
def test_a_damaged_recording_is_one_line_naming_its_column(column, row, value, reason, work):
    good = _recording("walk")
    col = {"x": good.xy[:, 0], "y": good.xy[:, 1], "frame": good.frame, "piece": good.piece}
    col[column][row] = value
    people = _people(work, good)
    before = tree(work)
    result = run("env", "generate", "--type", "Real", "--people", people, "-o", "out")
    assert_one_line(result, f"{people / 'walk.parquet'}: {reason}")
    assert tree(work) == before


@pytest.mark.parametrize("seconds", [0.0, 3.0])
def test_no_walker_long_enough_names_the_folder_the_window_and_the_longest_piece(seconds, work):
    if seconds:
        rec = read_csv(write_csv(work / "short.csv", walks_csv(seconds=seconds)))
    else:  # a recording without a single piece
        empty = np.zeros(0, dtype=np.int64)
        rec = Recording("short.csv", "short", "", "csv", np.zeros(0, dtype=str), empty, empty,
                        np.zeros((0, 2)))  # fmt: skip
    people = _people(work, rec)
    line = assert_one_line(run("env", "generate", "--type", "Real", "--people", people, "-o",
                               "out"), f"{people}: --window: no walker")  # fmt: skip
    assert f"the longest piece: {seconds:.1f} s" in line and "20 s" in line
    assert not (work / "out").exists()


@pytest.fixture()
def scene(work):
    """Eight walkers recorded for 4 s, 2 m apart: eight companions of a 3-s window."""
    return _people(work, read_csv(write_csv(work / "scene.csv", walks_csv(8, seconds=4.0))))


def _generate(people: Path, out: str, *args: str) -> list[Path]:
    result = run("env", "generate", "--type", "Real", "--people", people, "-o", out,
                 "--window", "3", "-q", *args)  # fmt: skip
    assert result.exit_code == 0, result.output
    return sorted(Path(out).glob("*.yaml"))


def _by_index(files: list[Path]) -> dict[int, str]:
    return {yaml.safe_load(f.read_text())["meta"]["index"]: f.read_text() for f in files}


def test_real_honours_start_and_seed(scene):
    whole = _by_index(_generate(scene, "a", "-n", "4", "--seed", "3"))
    tail = _by_index(_generate(scene, "b", "--start", "2", "-n", "2", "--seed", "3"))
    assert sorted(whole) == [0, 1, 2, 3] and sorted(tail) == [2, 3]
    assert all(tail[i] == whole[i] for i in tail)  # byte-identical: a function of index, seed
    orders = set()
    for seed in range(3):
        files = _generate(scene, f"s{seed}", "-n", "3", "--seed", str(seed))
        meta = [yaml.safe_load(f.read_text())["meta"] for f in files]
        assert {m["seed"] for m in meta} == {seed}
        orders.add(tuple(m["name"] for m in sorted(meta, key=lambda m: m["index"])))
    assert len(orders) > 1  # the seed draws the order of the walkers


def test_real_writes_each_environment_as_it_is_cut(scene, monkeypatch):
    seen = []
    cut = real._cut

    def counting(*args, **kwargs):
        seen.append(len(list(Path("out").glob("*.yaml"))))
        return cut(*args, **kwargs)

    monkeypatch.setattr(real, "_cut", counting)
    files = _generate(scene, "out", "-n", "6")
    assert len(files) == 6 and seen == [0, 1, 2, 3, 4, 5]
    assert not list(Path("out").glob(".*.tmp"))
