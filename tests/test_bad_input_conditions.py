"""Bad input, third round (issue 33): the command line against an environment file's
``flight:`` block (one precedence rule, one vocabulary, a summary that says where each part
came from), caches that trap a run (every cached artefact content-checked and rebuilt, with
one line), a name clash that named the temporary file, and a run silent at its start."""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import json
import random
from pathlib import Path

import numpy as np
import pytest
import typer

from nasfm import config
from nasfm.cli import _common, app
from nasfm.episodes.store import load_episode, save_episode
from nasfm.learn.datasets import Source, load_dataset, save_dataset
from nasfm.learn.models import load_model, make_model, save_model
from nasfm.pipeline import cache as cache_mod
from nasfm.sim.conditions import (
    FLIGHT_MODELS,
    PRESETS,
    SENSING_NAMES,
    STEADY_WIND,
    ConditionFlags,
    Conditions,
    resolve_conditions,
)
from nasfm.sim.sensing import SensingParams
from nasfm.sim.wind import WIND_MODES, WindParams
from nasfm.world.spec import load_env
from test_bad_input import GOOD_ENV, _policy, assert_one_line, run
from test_store import make_episode

# ----------------------------------------------------------------------------- class 4
#: file field -> part of the conditions
FIELDS = {"model": "flight", "sensing": "sensing", "wind": "wind", "latency": "latency"}
DEFAULTS = {"flight": "ideal", "sensing": "exact", "wind": "none", "latency": None}


def _expected(flags: dict, block: dict) -> tuple[Conditions, dict[str, str]]:
    """The rule written out on its own: per part the flag, else the file's field, else the
    default (a preset flag names every part first, under the other flags)."""
    names, sources = dict(DEFAULTS), dict.fromkeys(DEFAULTS, "default")
    for field, value in block.items():
        names[FIELDS[field]], sources[FIELDS[field]] = value, "file"
    preset = flags.get("flight") if flags.get("flight") not in (None, *FLIGHT_MODELS) else None
    if preset:
        c = PRESETS[preset]
        mode = c.sensing.mode.value + ("+seen" if c.sensing.obstacles == "range" else "")
        for part, value in (("flight", c.flight), ("sensing", mode),
                            ("wind", c.wind.mode.value),
                            ("latency", c.sensing.command_latency)):  # fmt: skip
            names[part], sources[part] = value, "preset"
    for part, value in flags.items():
        if not (part == "flight" and preset):
            names[part], sources[part] = value, "flag"
    mode, camera, seen = config.SENSING_NAMES[names["sensing"]]
    latency = names["latency"]
    if latency is None:
        latency = 0 if mode is config.SensingMode.EXACT else 1
    frame = "drone" if camera else "world"
    wind = WindParams(
        mode=names["wind"], mean=STEADY_WIND if names["wind"] == "steady" else (0.0, 0.0, 0.0)
    )
    sensing = SensingParams(mode=mode, command_latency=latency, people_frame=frame,
                            obstacles="range" if seen else "map",
                            people="camera" if seen else "truth")  # fmt: skip
    return Conditions(flight=names["flight"], sensing=sensing, wind=wind), sources


def _combinations(seed: int, n: int) -> list[tuple[dict, dict]]:
    """``n`` (flags, file block) pairs drawn over the whole vocabulary, each one that flies."""
    rng = random.Random(seed)
    flights = [*FLIGHT_MODELS, *PRESETS]
    out = []
    while len(out) < n:
        block = {f: rng.choice(v) for f, v in (("model", list(FLIGHT_MODELS)),
                                               ("sensing", list(SENSING_NAMES)),
                                               ("wind", list(WIND_MODES)),
                                               ("latency", [0, 2, 7]))
                 if rng.random() < 0.5}  # fmt: skip
        flags = {p: rng.choice(v) for p, v in (("flight", flights),
                                               ("sensing", list(SENSING_NAMES)),
                                               ("wind", list(WIND_MODES)),
                                               ("latency", [0, 1, 5]))
                 if rng.random() < 0.4}  # fmt: skip
        if block.get("wind", "none") != "none" and block.get("model", "ideal") == "ideal":
            continue  # a file that cannot fly by itself is refused on load (below)
        try:
            _expected(flags, block)
        except ValueError:
            continue  # wind for the ideal point mass: refused (below)
        out.append((flags, block))
    return out


def _env_text(block: dict) -> str:
    if not block:
        return GOOD_ENV
    lines = "".join(f"  {k}: {v}\n" for k, v in block.items())
    return GOOD_ENV + "flight:\n" + lines


@pytest.mark.parametrize("seed", range(4))
def test_the_command_line_overrides_the_file_field_by_field(seed, tmp_path):
    for flags, block in _combinations(seed, 40):
        path = tmp_path / "env.yaml"
        path.write_text(_env_text(block))
        env = load_env(path)
        flown = resolve_conditions(ConditionFlags(**flags), env.flight, str(path))
        expected, sources = _expected(flags, block)
        assert flown.conditions == expected, (flags, block)
        for part, _value, source in flown.parts:
            assert source.split()[0] == sources[part], (flags, block, part, source)
            if sources[part] == "file":
                assert source == f"file {path}"


def test_the_issues_examples(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text(_env_text({"model": "quadrotor", "wind": "gusts", "latency": 3}))
    block = load_env(path).flight

    def flown(**flags):
        return resolve_conditions(ConditionFlags(**flags), block, str(path)).conditions

    assert flown(latency=0).sensing.command_latency == 0  # an explicit 0 is not "not given"
    five = flown(latency=5)
    assert (five.flight, five.wind.mode.value, five.sensing.command_latency) == (
        "quadrotor", "gusts", 5)  # fmt: skip
    for wind in ("none", "steady"):  # with a preset, both override its wind alike
        c = resolve_conditions(ConditionFlags("quadrotor+mocap+gusts", wind=wind)).conditions
        assert c.wind.mode.value == wind and c.flight == "quadrotor"
        assert c.sensing == PRESETS["quadrotor+mocap+gusts"].sensing


def test_one_vocabulary_for_the_file_and_the_command_line(tmp_path):
    assert _common.SENSING_NAMES == tuple(config.SENSING_NAMES) == tuple(SENSING_NAMES)
    assert tuple(WIND_MODES) == _common.WIND_NAMES
    for sensing in _common.SENSING_NAMES:  # every name the command line takes, the file takes
        block = load_env_text(tmp_path, {"model": "ardrone", "sensing": sensing}).flight
        from_file = resolve_conditions(ConditionFlags(), block).conditions
        from_flag = resolve_conditions(ConditionFlags("ardrone", sensing)).conditions
        assert from_file == from_flag


def load_env_text(folder: Path, block: dict):
    path = folder / "env.yaml"
    path.write_text(_env_text(block))
    return load_env(path)


def test_the_summary_says_what_was_flown_and_where_from(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text(_env_text({"model": "quadrotor", "sensing": "onboard+camera"}))
    result = run("simulate", path, "--latency", "0", "--wind", "steady", "--max-steps", "2",
                 "--json")  # fmt: skip
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["flown"] == (
        f"flight quadrotor (file {path}), sensing onboard+camera (file {path}), "
        "wind steady (flag --wind), latency 0 steps (flag --latency)"
    )
    assert summary["conditions"] == "quadrotor + onboard + steady + camera"
    preset = run("simulate", path, "--flight", "ardrone+onboard", "--max-steps", "2")
    assert preset.exit_code == 0, preset.output
    assert ("flight ardrone (preset ardrone+onboard), sensing onboard (preset "
            "ardrone+onboard), wind none (preset ardrone+onboard)") in preset.stdout  # fmt: skip
    plain = tmp_path / "plain.yaml"
    plain.write_text(GOOD_ENV)
    default = json.loads(run("simulate", plain, "--max-steps", "2", "--json").stdout)
    assert default["flown"].startswith("flight ideal (default), sensing exact (default)")


#: name -> (block written, command-line options, text the one line must hold besides the file)
BAD_BLOCKS = {
    "sensing-unknown": ({"sensing": "onboard+lidar"}, [], "flight.sensing"),
    "sensing-number": ({"sensing": 3}, [], "flight.sensing"),
    "model-preset": ({"model": "quadrotor+mocap"}, [], "flight.model"),
    "model-unknown": ({"model": "blimp"}, [], "flight.model"),
    "wind-unknown": ({"model": "quadrotor", "wind": "storm"}, [], "flight.wind"),
    "wind-without-model": ({"wind": "gusts"}, [], "flight"),
    "latency-negative": ({"latency": -1}, [], "flight.latency"),
    "latency-huge": ({"latency": 65}, [], "flight.latency"),
    "latency-text": ({"latency": '"two"'}, [], "flight.latency"),
    "unknown-field": ({"models": "quadrotor"}, [], "flight.models"),
    # the file flies alone, the command line makes it the ideal point mass in gusts
    "ideal-over-gusts": ({"model": "quadrotor", "wind": "gusts"}, ["--flight", "ideal"],
                         "flight.wind: gusts: the ideal point mass (flag --flight)"),
    "ideal-over-steady": ({"model": "ardrone", "wind": "steady", "sensing": "mocap"},
                          ["--flight", "ideal"], "flight.wind: steady"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD_BLOCKS))
def test_a_bad_flight_block_is_one_line_and_flies_nothing(case, tmp_path):
    block, options, needle = BAD_BLOCKS[case]
    path = tmp_path / "env.yaml"
    path.write_text(_env_text(block))
    out = tmp_path / "ep.parquet"
    line = assert_one_line(run("simulate", path, *options, "--out", out), needle)
    assert str(path) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env.yaml"]  # nothing written


#: command -> the arguments that reach its conditions (before any work is done)
COMMAND_ARGS = {
    ("simulate",): ["{env}"],
    ("evaluate",): ["--stage", "AB", "--count", "1"],
    ("record",): ["-t", "K", "-n", "1", "-o", "{out}"],
    ("reproduce",): ["--quick", "-o", "{out}"],
    ("ros", "sim"): ["{env}"],
    ("ros2", "sim"): ["{env}"],
    ("ros2", "run"): ["{env}", "--models", "{out}"],
}


def _commands_with_condition_flags(group: typer.Typer, prefix=()) -> set[tuple[str, ...]]:
    found = set()
    for command in group.registered_commands:
        name = command.name or command.callback.__name__
        if "latency" in inspect.signature(command.callback).parameters:
            found.add((*prefix, name))
    for sub in group.registered_groups:
        found |= _commands_with_condition_flags(sub.typer_instance, (*prefix, sub.name))
    return found


def test_every_command_with_the_flags_goes_through_the_one_function(tmp_path, monkeypatch):
    assert _commands_with_condition_flags(app) == set(COMMAND_ARGS)
    seen = []

    def spy(*args):
        seen.append(args)
        raise ValueError("the one function was asked")

    env = tmp_path / "env.yaml"
    env.write_text(_env_text({"model": "quadrotor"}))
    for command, args in COMMAND_ARGS.items():
        module = inspect.getmodule(_callback(command))
        monkeypatch.setattr(module, "conditions_of", spy)
        filled = [a.format(env=env, out=tmp_path / "out") for a in args]
        line = assert_one_line(run(*command, *filled, "--latency", "4", "--wind", "none"),
                               "the one function was asked")  # fmt: skip
        assert line == "error: the one function was asked"
        assert seen[-1][:4] == (None, None, "none", 4), command
    assert not (tmp_path / "out").exists()


def _callback(command: tuple[str, ...]):
    group = app
    for name in command[:-1]:
        group = next(g.typer_instance for g in group.registered_groups if g.name == name)
    return next(c.callback for c in group.registered_commands
                if (c.name or c.callback.__name__) == command[-1])  # fmt: skip


# ----------------------------------------------------------------------------- class 5


def _toy_dataset():
    """The bad-input suite's toy AB dataset, its samples from one named episode (loadable)."""
    ds = _policy("AB")
    return dataclasses.replace(ds, sources=(Source("A-0000", "0" * 64, "A", 0, "train", 32, 32),))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: max(1, len(data) // 2)])


def _artefact_writers(folder: Path):
    """kind -> a stage's compute that writes one artefact of that kind and names it."""
    dataset = _toy_dataset()

    def write_dataset():
        save_dataset(dataset, folder / "datasets" / "policy-AB.npz")
        return {"file": str(folder / "datasets" / "policy-AB.npz")}

    def write_model():
        return {"file": str(save_model(make_model("policy", "mlp3", dataset),
                                       folder / "models" / "policy-AB-mlp3.npz"))}  # fmt: skip

    def write_episode():
        save_episode(make_episode(30), folder / "episodes" / "show.parquet")
        return {"file": str(folder / "episodes" / "show.parquet")}

    def write_json():
        from nasfm.io_utils import atomic_write_text

        atomic_write_text(folder / "study" / "chosen.json", json.dumps({"name": "mlp3"}))
        return {"file": str(folder / "study" / "chosen.json")}

    loaders = {"dataset": load_dataset, "model": load_model, "episode": load_episode,
               "json": lambda p: json.loads(Path(p).read_text())}  # fmt: skip
    writers = {"dataset": write_dataset, "model": write_model, "episode": write_episode,
               "json": write_json}  # fmt: skip
    return writers, loaders


@pytest.mark.parametrize("how", ["json", "files"])
@pytest.mark.parametrize("kind", ["dataset", "model", "episode", "json"])
def test_a_damaged_cached_artefact_is_rebuilt_and_said_once(kind, how, tmp_path, capsys):
    cache = tmp_path / "cache"
    writers, loaders = _artefact_writers(tmp_path)
    calls = []

    def compute():
        calls.append(1)
        return writers[kind]()

    def stage():
        if how == "json":  # the stage names its file only in its output: written files count
            return cache_mod.cached_json(cache, f"stage-{kind}", {"k": 1}, compute)
        return cache_mod.cached_files(cache, f"stage-{kind}", {"k": 1}, compute,
                                      lambda out: [out["file"]])  # fmt: skip

    out, hit = stage()
    assert not hit and stage() == (out, True) and len(calls) == 1
    file = Path(out["file"])
    for damage in ("truncate", "garbage", "remove"):
        if damage == "truncate":
            _truncate(file)
        elif damage == "garbage":
            file.write_bytes(bytes(range(256)))
        else:
            file.unlink()
        capsys.readouterr()
        assert not cache_mod.is_cached(cache, f"stage-{kind}", {"k": 1})
        again, hit = stage()
        assert not hit and again == out, damage
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"warning: cache: {file}: ") and "rebuilding" in line, line
        assert ("missing" if damage == "remove" else "damaged") in line
        loaders[kind](file)  # the rebuilt file reads
        assert stage()[1] is True and capsys.readouterr().err == ""


@pytest.mark.parametrize("which", ["entry", "record"])
@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "not-a-mapping"])
def test_a_damaged_cache_json_is_rebuilt_naming_it(which, damage, tmp_path, capsys):
    cache = tmp_path / "cache"
    model = tmp_path / "m.bin"

    def compute():
        model.write_bytes(b"weights" * 50)
        return {"file": str(model), "text": "x" * 2000}

    def stage():
        return cache_mod.cached_files(cache, "train-x", 7, compute, lambda o: [o["file"]])

    first, _ = stage()
    suffix = ".sha256.json" if which == "record" else ".json"
    (path,) = [p for p in cache.iterdir() if p.name.endswith(suffix) and
               (which == "record" or not p.name.endswith(".sha256.json"))]  # fmt: skip
    if damage == "truncate":
        _truncate(path)
    elif damage == "garbage":
        path.write_bytes(b"\xff\xfe\x00garbage")
    elif damage == "empty":
        path.write_text("")
    else:
        path.write_text("[1, 2]" if which == "record" else "17")
    capsys.readouterr()
    again, hit = stage()
    assert not hit and again == first
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"warning: cache: {path}: ") and line.endswith("rebuilding train-x")
    assert stage()[1] is True


def test_the_pipelines_train_stage_rebuilds_a_truncated_dataset(tmp_path, capsys):
    """A truncated dataset used to be reported cached and fail later, on every rerun."""
    from nasfm.pipeline.learning import Place, train_stage
    from nasfm.pipeline.settings import ReproduceSettings

    settings = ReproduceSettings(out=tmp_path, quick=True, epochs=1)
    place = Place(settings, tmp_path / "cache", tmp_path / "models", print)
    dataset = _toy_dataset()
    first = train_stage(place, "policy", "AB", lambda: dataset, {"k": 1})
    data = tmp_path / "datasets" / "policy-AB.npz"
    _truncate(data)
    capsys.readouterr()
    again = train_stage(place, "policy", "AB", lambda: dataset, {"k": 1})
    captured = capsys.readouterr()
    assert f"warning: cache: {data}: damaged" in captured.err
    assert "(trained)" in captured.out and "(cached)" not in captured.out
    assert again["files"] == first["files"]
    assert load_dataset(data).counts() == dataset.counts()


def test_recorded_demonstrations_say_which_file_is_recorded_again(tmp_path, capsys):
    from nasfm.episodes.record import RecordJob, record_many
    from nasfm.episodes.record.worker import episode_path

    job = RecordJob("Collision", 2, 0, tmp_path / "C")
    record_many([job], workers=1, progress=False)
    episode, manifest = episode_path(job.out_dir, "Collision", 1), job.out_dir / "manifest.json"
    _truncate(episode)
    _truncate(manifest)
    capsys.readouterr()
    (summary,) = record_many([job], workers=1, progress=False)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"warning: {manifest}: damaged (") and "written again" in lines[0]
    assert lines[1].startswith(f"warning: {episode}: ") and "recording it again" in lines[1]
    assert (summary.recorded, summary.corrupt) == (1, 1)
    load_episode(episode)
    assert json.loads(manifest.read_text())["indices"] == [0, 1]


# ----------------------------------------------------------------------------- class 6: a clash


@pytest.mark.parametrize("writer", ["env", "dataset", "episode", "text"])
def test_a_name_clash_names_the_target_not_its_temporary_file(writer, tmp_path):
    from nasfm.io_utils import atomic_write_text
    from nasfm.world.generate import generate
    from nasfm.world.spec import save_env

    target = tmp_path / {"env": "K.yaml", "dataset": "d.npz",
                         "episode": "e.parquet", "text": "t.json"}[writer]  # fmt: skip
    target.mkdir()  # a folder where the file goes
    write = {
        "env": lambda: save_env(generate("K", 0, 0), target),
        "dataset": lambda: save_dataset(_policy("AB"), target),
        "episode": lambda: save_episode(make_episode(10), target),
        "text": lambda: atomic_write_text(target, "{}"),
    }[writer]
    with pytest.raises(OSError) as err:
        write()
    assert err.value.filename == str(target), err.value
    assert ".tmp" not in str(err.value)
    assert not [p for p in tmp_path.rglob("*.tmp")]


@pytest.mark.parametrize("command", ["env", "record"])
def test_the_command_line_names_the_clashing_file(command, tmp_path):
    out = tmp_path / "out"
    target = out / ("K-0000.yaml" if command == "env" else "manifest.json")
    target.mkdir(parents=True)
    args = (
        ["env", "generate", "-t", "K", "-n", "1", "-o", out]
        if command == "env"
        else ["record", "-t", "K", "-n", "1", "-c", "follow", "-o", out, "-w", "1", "-q"]
    )
    line = assert_one_line(run(*args), str(target))
    assert ".tmp" not in line and "directory" in line.lower()
    assert not list(tmp_path.rglob("*.tmp")) and not [p for p in out.glob("*.yaml") if p.is_file()]


# ----------------------------------------------------------------------------- class 7: silence


def test_a_chunk_reports_progress_before_its_first_episode_ends(monkeypatch, tmp_path):
    from nasfm.episodes.record import worker

    heard = []
    monkeypatch.setattr(worker, "report_progress", heard.append)
    task = worker.ChunkTask("K", [0, 1], 0, "follow", str(tmp_path), None)
    result = worker.record_chunk(task)
    steps = min(r["frames"] for r in result["episodes"])
    assert len(heard) >= 10 and heard[0] < 1.0  # a share of an episode, long before its end
    assert np.isclose(sum(heard), 2.0)
    assert steps > 100


def test_reproduce_says_what_it_does_before_the_first_stage(monkeypatch, tmp_path):
    import nasfm.pipeline.reproduce as pipeline

    said = []

    def stages(settings, log):
        said.append("stages began")
        return {"timings_s": {}, "episodes": 0}

    monkeypatch.setattr(pipeline, "reproduce", stages)
    result = run("reproduce", "--quick", "--workers", "1", "-o", tmp_path / "r")
    assert result.exit_code == 0, result.output
    err = " ".join(result.stderr.split())
    assert "reproduce into" in err and "1 worker" in err and "flight ideal (default)" in err
    assert "demos: recording the demonstration sets" in err
    assert said == ["stages began"]


def test_generated_flag_cases_cover_the_vocabulary():
    drawn = itertools.chain(*(_combinations(s, 40) for s in range(4)))
    seen = {(p, v) for flags, block in drawn for p, v in [*flags.items(), *block.items()]}
    for name in (*FLIGHT_MODELS, *PRESETS):
        assert ("flight", name) in seen
    for name in SENSING_NAMES:
        assert ("sensing", name) in seen  # every name, as a flag and as a file's field
