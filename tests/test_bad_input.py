"""Malformed inputs: every bad file gives ONE line naming it and the problem, exit 1, no
traceback, nothing written. Environment files, episodes, datasets, model files, output paths."""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.learn.datasets import (
    COLLISION_FEATURES,
    COLLISION_LAYOUT,
    PATH_LAYOUT,
    Dataset,
    Standardisation,
    save_dataset,
)
from nasfm.learn.models import make_model, model_filename, save_model
from nasfm.learn.modelset import ModelSet
from nasfm.perception.features import LAYOUTS
from nasfm.world.generate import generate
from nasfm.world.spec import save_env

runner = CliRunner()

GOOD_ENV = """\
meta: {type: custom, seed: 0}
drone: {position: [0.0, -1.5, 2.2], velocity: [0.0, 0.0, 0.0]}
companion:
  position: [0.0, 0.0]
  goals: [[12.0, 0.5]]
  speed: 0.7
trunks:
  - {center: [6.0, 0.4], radius: 0.5, height: 6.0}
time_limit: 60.0
"""


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def assert_one_line(result, *needles: str) -> str:
    """Exit 1, one line on stderr holding every needle, no traceback."""
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _env(old: str = "", new: str = "", extra: str = "") -> bytes:
    text = GOOD_ENV.replace(old, new, 1) if old else GOOD_ENV
    assert old == "" or old in GOOD_ENV
    return (text + extra).encode()


def _many(key: str, item: str, n: int) -> str:
    return f"{key}:\n" + "".join(f"  - {item}\n" for _ in range(n))


LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n"
    for p, c in zip("abcdefgh", "bcdefghi", strict=False)
)

#: name -> (file bytes, text the one line must hold)
ENV_CASES: dict[str, tuple[bytes, str]] = {
    "binary": (bytes(range(256)) * 4, "binary data"),
    "utf16-bom": (GOOD_ENV.encode("utf-16"), "UTF-16"),
    "utf16-le-no-bom": (GOOD_ENV.encode("utf-16-le"), "UTF-16"),
    "latin1": ("meta: {type: custom, name: café}\n".encode("latin-1") + _env(), "not UTF-8"),
    "billion-laughs": (LAUGHS.encode(), "aliases"),
    "alias": (_env(extra="bounds: {min: &m [-50, -50, 0], max: *m}\n"), "aliases"),
    "merge-key": (_env(extra="walls:\n  - {<<: {size: [1, 1, 1]}, center: [3, 3, 1]}\n"), "merge"),
    "duplicate-drone": (
        _env(extra="drone: {position: [1.0, 1.0, 1.0]}\n"),
        "duplicate key 'drone'",
    ),
    "duplicate-nested": (
        _env(
            "drone: {position: [0.0, -1.5, 2.2],",
            "drone: {position: [0, 1, 2], position: [0, -1.5, 2.2],",
        ),
        "duplicate key 'position'",
    ),
    "deep-nesting": (_env(extra="x: " + "[" * 100 + "]" * 100 + "\n"), "nested deeper"),
    "python-tag": (_env(extra="x: !!python/object/apply:os.system [ls]\n"), "not valid YAML"),
    "yaml-syntax": (b"companion: [unclosed\n", "line 2: not valid YAML"),
    "top-level-list": (b"- 1\n- 2\n", "expected a mapping"),
    "empty": (b"", "expected a mapping"),
    "radius-true": (
        _env("radius: 0.5", "radius: true"),
        "trunks[0].radius: Input should be a valid number, got True",
    ),
    "radius-string": (
        _env("radius: 0.5", 'radius: "0.5"'),
        "trunks[0].radius: Input should be a valid number",
    ),
    "position-strings": (
        _env("position: [0.0, 0.0]", 'position: ["0", "0"]'),
        "companion.position[0]",
    ),
    "flag-string": (
        _env("speed: 0.7", 'speed: 0.7\n  goals_hidden: "yes"'),
        "goals_hidden: Input should be a valid boolean",
    ),
    "seed-string": (_env("seed: 0", 'seed: "0"'), "meta.seed"),
    "nan": (_env("height: 6.0", "height: .nan"), "trunks[0].height: must be a finite number"),
    "inf": (_env("position: [0.0, 0.0]", "position: [.inf, 0.0]"), "must be a finite number"),
    "time-limit-1e9": (
        _env("time_limit: 60.0", "time_limit: 1e9"),
        "time_limit: Input should be less than or equal to 3600",
    ),
    "time-limit-1e20": (
        _env("time_limit: 60.0", "time_limit: 1.0e+20"),
        "time_limit: Input should be less than or equal to 3600",
    ),
    "time-limit-1e308": (
        _env("time_limit: 60.0", "time_limit: 1e308"),
        "less than or equal to 3600",
    ),
    "time-limit-negative": (
        _env("time_limit: 60.0", "time_limit: -1"),
        "time_limit: Input should be greater than 0",
    ),
    "too-many-goals": (
        _env(
            "  goals: [[12.0, 0.5]]\n",
            "  " + _many("goals", "[12.0, 0.5]", 1001).replace("\n  -", "\n    -"),
        ),
        "companion.goals: List should have at most 1000 items",
    ),
    "too-many-bots": (
        _env(extra=_many("bots", "{start: [20, 0], goal: [20, 9]}", 201)),
        "bots: List should have at most 200 items",
    ),
    "too-many-obstacles": (
        _env(
            extra=_many("canopies", "{center: [30, 30, 3], radius: 1}", 2600)
            + _many("walls", "{center: [40, 40, 1], size: [1, 1, 1]}", 2600)
        ),
        "more than the maximum 5000",
    ),
    "file-too-large": (_env(extra="#" + "x" * 1_100_000 + "\n"), "larger than the maximum"),
    "speed-1e308": (
        _env("speed: 0.7", "speed: 1e308"),
        "companion.speed: Input should be less than or equal to 5",
    ),
    "drone-velocity-1e308": (
        _env("velocity: [0.0, 0.0, 0.0]", "velocity: [1e308, 0.0, 0.0]"),
        "drone.velocity[0]",
    ),
    "coordinate-far": (
        _env("goals: [[12.0, 0.5]]", "goals: [[1e7, 0.5]]"),
        "beyond the maximum coordinate",
    ),
    "drone-inside-companion": (
        _env("position: [0.0, -1.5, 2.2]", "position: [0.1, 0.0, 1.0]"),
        "inside the body of companion",
    ),
    "obstacle-outside-bounds": (
        _env(
            extra="bounds: {min: [-20, -20, 0], max: [20, 20, 5]}\n"
            "walls:\n  - {center: [100, 0, 1], size: [1, 1, 1]}\n"
        ),
        "walls[0]: lies entirely outside bounds",
    ),
    "unknown-key": (_env(extra="drones: 3\n"), "drones: unknown key"),
    "missing-companion": (b"drone: {position: [0.0, 0.0, 1.0]}\n", "companion: missing field"),
    "unknown-type": (_env("type: custom", "type: Q"), "meta: type 'Q' is not one of"),
    "wait-count": (
        _env("speed: 0.7", "speed: 0.7\n  wait: [1.0, 2.0]"),
        "wait: has 2 values but there are 1 goals",
    ),
}


def test_the_good_environment_is_accepted(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD_ENV)
    result = run("env", "validate", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == f"ok {path}"


@pytest.mark.parametrize("case", sorted(ENV_CASES))
def test_a_bad_environment_file_is_one_line(case, tmp_path):
    data, needle = ENV_CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_bytes(data)
    line = assert_one_line(run("env", "validate", path), needle)
    assert line.startswith(str(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # nothing written


@pytest.mark.parametrize(
    "case", ["binary", "utf16-bom", "latin1", "time-limit-1e308", "duplicate-drone"]
)
def test_simulate_refuses_a_bad_file_and_writes_nothing(case, tmp_path):
    data, needle = ENV_CASES[case]
    path = tmp_path / "env.yaml"
    path.write_bytes(data)
    out = tmp_path / "ep.parquet"
    line = assert_one_line(run("simulate", path, "--out", out), needle)
    assert str(path) in line
    assert not out.exists()


def test_validate_goes_on_after_a_bad_file(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(GOOD_ENV)
    bad = [tmp_path / f"{c}.yaml" for c in ("binary", "utf16-bom", "latin1")]
    for path in bad:
        path.write_bytes(ENV_CASES[path.stem][0])
    missing = tmp_path / "missing.yaml"
    result = run("env", "validate", bad[0], good, bad[1], missing, bad[2], tmp_path)
    assert result.exit_code == 1
    errors = result.stderr.splitlines()
    assert [line.split(":")[0] for line in errors] == [
        str(p) for p in (bad[0], bad[1], missing, bad[2], tmp_path)
    ]
    assert "no such file" in errors[2] and "is a folder" in errors[4]
    assert result.stdout.strip() == f"ok {good}"


# ----------------------------------------------------------------------------- output paths


@pytest.fixture()
def env_file(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text(GOOD_ENV)
    return path


@pytest.mark.parametrize("where", ["below-a-file", "onto-a-folder"])
def test_simulate_out_that_cannot_be_written(where, env_file, tmp_path):
    if where == "below-a-file":
        out, needle = env_file / "ep.parquet", "is a file, not a folder"
    else:
        out, needle = tmp_path / "folder", "is a folder"
        out.mkdir()
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert_one_line(run("simulate", env_file, "--out", out, "--max-steps", "2"), needle)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_simulate_prints_seed_zero(env_file):
    result = run("simulate", env_file, "--max-steps", "2", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["seed"] == 0


# ----------------------------------------------------------------------------- episodes


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """A recorded D episode (5 bots: person columns) of 4 frames."""
    folder = tmp_path_factory.mktemp("episode")
    env = folder / "D.yaml"
    save_env(generate("D", 0, 0), env)
    ep = folder / "ep.parquet"
    result = run("simulate", env, "--max-steps", "3", "--out", ep)
    assert result.exit_code == 0, result.output
    return ep


def _rewrite(src: Path, dst: Path, table: pa.Table) -> None:
    pq.write_table(table, dst)


def _with_column(table: pa.Table, name: str, row: int, value: float) -> pa.Table:
    col = table.column(name).to_numpy().copy()
    col[row] = value
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(name), pa.array(col, type=pa.float64()))


def _with_meta(table: pa.Table, key: str, value: str) -> pa.Table:
    meta = dict(table.schema.metadata)
    meta[f"nasfm.{key}".encode()] = value.encode()
    return table.replace_schema_metadata(meta)


def _bad_episode(case: str, good: Path, dst: Path) -> None:
    table = pq.read_table(good)
    env = table.schema.metadata[b"nasfm.env"].decode()
    edits = {
        "nan-position": lambda t: _with_column(t, "drone_x", 1, float("nan")),
        "inf-position": lambda t: _with_column(t, "person2_x", 2, float("inf")),
        "1e308-position": lambda t: _with_column(t, "companion_y", 0, 1e308),
        "1e308-speed": lambda t: _with_column(t, "drone_vx", 0, 1e308),
        "zero-rows": lambda t: t.slice(0, 0),
        "too-few-people": lambda t: _with_meta(t, "people", "1"),
        "people-bomb": lambda t: _with_meta(t, "people", "1000000000"),
        "people-negative": lambda t: _with_meta(t, "people", "-3"),
        "env-alias": lambda t: _with_meta(t, "env", env + "x: &a [1]\ny: *a\n"),
        "env-duplicate": lambda t: _with_meta(t, "env", env + "time_limit: 5.0\ntime_limit: 6.0\n"),
        "env-time-limit": lambda t: _with_meta(t, "env", env + "time_limit: 1e20\n"),
        "schema-version": lambda t: _with_meta(t, "schema_version", "2"),
    }
    if case == "garbage":
        dst.write_bytes(bytes(range(256)) * 16)
    elif case == "truncated":
        dst.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    else:
        _rewrite(good, dst, edits[case](table))


EPISODE_CASES = {
    "nan-position": "column 'drone_x' row 1: nan is not a finite value",
    "inf-position": "column 'person2_x' row 2: inf",
    "1e308-position": "column 'companion_y' row 0: 1e+308 is not a finite value within ±10000 m",
    "1e308-speed": "column 'drone_vx' row 0",
    "zero-rows": "holds no frames (0 rows)",
    "too-few-people": "nasfm.people: 1 people, but its environment has the companion and",
    "people-bomb": "nasfm.people: 1000000000 people is more than the maximum 201",
    "people-negative": "nasfm.people: '-3' is not a positive integer",
    "env-alias": "nasfm.env: line",
    "env-duplicate": "duplicate key 'time_limit'",
    "env-time-limit": "time_limit: Input should be less than or equal to 3600",
    "schema-version": "schema version '2' is not supported",
    "garbage": "not a Parquet file",
    "truncated": "not a Parquet file",
}


def test_the_good_episode_replays(episode, tmp_path):
    out = tmp_path / "page.html"
    result = run("replay", episode, "--out", out)
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 0


@pytest.mark.parametrize("case", sorted(EPISODE_CASES))
def test_a_bad_episode_is_one_line_and_no_replay(case, episode, tmp_path):
    bad = tmp_path / f"{case}.parquet"
    _bad_episode(case, episode, bad)
    out = tmp_path / "page.html"
    line = assert_one_line(run("replay", bad, "--out", out), EPISODE_CASES[case])
    assert line.startswith(f"error: {bad}")
    assert not out.exists()


# ----------------------------------------------------------------------------- datasets


def _toy_dataset(kind: str, stage: str, layout: str, names: tuple[str, ...], O: int) -> Dataset:
    n = 32
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(n, len(names))), rng.normal(size=(n, O))
    if kind == "collision":
        Y = (Y > 1.0).astype(np.float64)
    split = np.repeat(np.arange(3, dtype=np.int8), [16, 8, 8])
    std = Standardisation.fit(X, Y, standardise_y=kind != "collision")
    targets = tuple(f"y{i}" for i in range(O))
    return Dataset(kind, stage, layout, names, targets, X, Y, split,
                   np.zeros(n, dtype=np.int32), std, ())  # fmt: skip


def _policy(stage: str) -> Dataset:
    layout = "vertical" if stage in ("AB", "D") else "full"
    return _toy_dataset("policy", stage, layout, tuple(LAYOUTS[layout]), 3)


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("dataset") / "ab.npz"
    save_dataset(_policy("AB"), path)
    return path


def _npz_with(good: Path, dst: Path, **changes) -> None:
    with np.load(good, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays.update(changes)
    np.savez(dst, **arrays)


def _bad_dataset(case: str, good: Path, dst: Path) -> None:
    if case == "garbage":
        dst.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 8)
    elif case == "truncated":
        dst.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif case == "nan-features":
        with np.load(good) as npz:
            X = npz["X"].copy()
        X[3, 1] = np.nan
        _npz_with(good, dst, X=X)
    elif case == "bad-json":
        _npz_with(good, dst, metadata=np.array("{not json"))
    elif case == "no-metadata":
        with np.load(good) as npz:
            np.savez(dst, X=npz["X"])
    elif case == "zip-bomb":  # 60 MB of zeros, a few kB on disk; the maximum is lowered below
        buf = io.BytesIO()
        np.save(buf, np.zeros(7_500_000))
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("X.npy", buf.getvalue())


DATASET_CASES = {
    "garbage": "not a NASFM dataset file",
    "truncated": "not a NASFM dataset file",
    "nan-features": "array 'X' row 3 holds NaN or inf",
    "bad-json": "metadata is not valid JSON",
    "no-metadata": "no metadata",
    "zip-bomb": "unpacks to 60.0 MB, more than the maximum 10.0 MB",
}


@pytest.mark.parametrize("case", sorted(DATASET_CASES))
def test_a_bad_dataset_is_one_line_and_trains_nothing(case, dataset_file, tmp_path, monkeypatch):
    import nasfm.learn.datasets.files as datasets

    monkeypatch.setattr(datasets, "MAX_DATASET_BYTES", 10_000_000)
    bad = tmp_path / f"{case}.npz"
    _bad_dataset(case, dataset_file, bad)
    out = tmp_path / "models"
    line = assert_one_line(
        run("train", "policy", "--dataset", bad, "--out", out), DATASET_CASES[case]
    )
    assert str(bad) in line
    assert not out.exists()


# ----------------------------------------------------------------------------- model files


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A folder of untrained models (AB policy, predictor, detector) and a KL policy beside it."""
    root = tmp_path_factory.mktemp("models")
    folder = root / "models"
    folder.mkdir()
    path_names = tuple(f"inc_{k}" for k in range(1, 11))
    predictor = _toy_dataset("predictor", "paths", PATH_LAYOUT, path_names, 1)
    detector = _toy_dataset("collision", "collision", COLLISION_LAYOUT, COLLISION_FEATURES, 1)
    for kind, name, ds in (
        ("policy", "mlp3", _policy("AB")),
        ("predictor", "mlp3", predictor),
        ("collision", "mlp2", detector),
    ):
        save_model(make_model(kind, name, ds), folder / model_filename(kind, ds.stage, name))
    for stage in ("KL", "Lab"):
        save_model(make_model("policy", "mlp3", _policy(stage)), root / f"{stage}.npz")
    return root


@pytest.fixture()
def model_dir(models, tmp_path):
    folder = tmp_path / "models"
    shutil.copytree(models / "models", folder)
    return folder


def test_the_good_models_fly(model_dir, env_file, tmp_path):
    out = tmp_path / "ep.parquet"
    ctrl = f"nasfm:{model_dir},policy=policy-AB-mlp3"
    result = run("simulate", env_file, "--controller", ctrl, "--max-steps", "2", "--out", out)
    assert result.exit_code == 0, result.output
    assert out.exists()


def test_the_thesis_detector_stays_the_default_beside_the_visited_state_one(model_dir):
    shutil.copy(model_dir / "collision-collision-mlp2.npz",
                model_dir / "collision-collision-mlp2-visited.npz")  # fmt: skip
    default = ModelSet.load(model_dir, "policy-AB-mlp3")
    visited = ModelSet.load(model_dir, "policy-AB-mlp3", collision="mlp2-visited")
    assert default.detector.model.path.name == "collision-collision-mlp2.npz"
    assert visited.detector.model.path.name == "collision-collision-mlp2-visited.npz"


def _break_models(case: str, folder: Path, models: Path) -> tuple[str, str]:
    """Damage the folder for ``case``; return the controller option and the expected text."""
    policy = folder / "policy-AB-mlp3.npz"
    base = f"nasfm:{folder},policy=policy-AB-mlp3"
    if case in ("KL-over-AB", "Lab-over-AB"):
        stage = case.split("-")[0]
        shutil.copy(models / f"{stage}.npz", policy)
        return base, f"holds a policy model of stage {stage}"
    if case == "predictor-as-collision":
        shutil.copy(folder / "predictor-paths-mlp3.npz", folder / "collision-collision-mlp2.npz")
        return base, "holds a predictor model of stage paths"
    if case == "predictor-named-as-collision":
        return base + ",collision=predictor-paths-mlp3", "a kind 'collision' model is needed"
    if case == "policy-named-as-predictor":
        return base + ",predictor=policy-AB-mlp3", "a kind 'predictor' model is needed"
    if case == "truncated":
        policy.write_bytes(policy.read_bytes()[:200])
        return base, "not a NASFM model file"
    if case == "garbage":
        policy.write_bytes(bytes(range(256)) * 4)
        return base, "not a NASFM model file"
    if case == "nan-weights":
        with np.load(policy) as npz:
            arrays = {k: npz[k] for k in npz.files}
        key = next(k for k in arrays if k.startswith("param."))
        arrays[key] = np.full_like(arrays[key], np.nan)
        np.savez(policy, **arrays)
        return base, "are not finite numbers"
    if case == "unknown-name":
        return (
            f"nasfm:{folder},policy=mlp4",
            "no model named 'mlp4' (its policy models: policy-AB-mlp3)",
        )
    raise AssertionError(case)


MODEL_CASES = (
    "KL-over-AB",
    "Lab-over-AB",
    "predictor-as-collision",
    "predictor-named-as-collision",
    "policy-named-as-predictor",
    "truncated",
    "garbage",
    "nan-weights",
    "unknown-name",
)


@pytest.mark.parametrize("case", MODEL_CASES)
def test_a_model_file_of_the_wrong_kind_stage_or_state_is_one_line(
    case, model_dir, models, env_file, tmp_path
):
    ctrl, needle = _break_models(case, model_dir, models)
    out = tmp_path / "ep.parquet"
    assert_one_line(
        run("simulate", env_file, "--controller", ctrl, "--max-steps", "2", "--out", out), needle
    )
    assert not out.exists()


def test_evaluate_warns_of_an_empty_model_folder(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run("evaluate", "--stage", "AB", "--models", empty, "--count", "1", "--baselines",
                 "follow", "--json", "--envs", "A")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert f"warning: {empty}: no policy-AB-*.npz model files" in result.stderr
    rows = json.loads(result.stdout)
    assert [r["controller"] for r in rows] == ["follow"]
