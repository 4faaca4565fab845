"""End to end: `nasfm reproduce` on tiny settings, and the evaluation's figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.evaluation.evaluate import behaviour, summarise
from nasfm.pipeline.runner import Runner
from nasfm.sim.episode import Episode
from nasfm.sim.state import Outcome
from nasfm.world.spec import parse_env

SPEC = parse_env(
    {"drone": {"position": [0.0, 1.0, 2.0]}, "companion": {"position": [0, 0], "goals": [[9, 0]]}}
)


def walking_episode(offset):
    T = 31
    x = np.linspace(0.0, 1.0, T)
    people = np.zeros((T, 1, 2))
    people[:, 0, 0] = x
    vel = np.zeros((T, 1, 2))
    vel[:, 0, 0] = 1.0
    drone = np.zeros((T, 3))
    drone[:, :2] = people[:, 0] + offset
    drone[:, 2] = 1.2
    return Episode(SPEC, "test", Outcome.REACHED, drone, np.zeros((T, 3)), np.zeros((T, 3)),
                   people, vel, np.zeros(T, dtype=np.int8))  # fmt: skip


def test_behaviour_tells_behind_from_beside():
    assert behaviour(walking_episode([-1.5, 0.0]))["frac_behind"] == 1.0
    assert behaviour(walking_episode([0.0, 1.5]))["frac_beside"] == 1.0
    assert behaviour(walking_episode([1.5, 0.2]))["frac_ahead"] == 1.0
    assert behaviour(walking_episode([0.0, 1.5]))["mean_jerk"] == 0.0


def test_summarise_aggregates_per_type_and_controller():
    rows = [
        {"env_type": "A", "controller": "c", "mean_metric": m, "duration_s": 60.0, "contacts": k,
         "time_in_personal_space_s": 6.0, "mean_distance_m": 1.0, "mean_jerk": 0.0,
         "frac_behind": 0.0, "frac_beside": 1.0}
        for m, k in ((0.5, 0), (0.7, 2))
    ]  # fmt: skip
    (s,) = summarise(rows)
    assert s["episodes"] == 2
    assert s["mean_metric"] == 0.6
    assert s["episodes_with_contact"] == 1
    assert s["contacts_per_min"] == 1.0
    assert abs(s["frac_in_personal_space"] - 0.1) < 1e-12
    assert abs(s["ci95"] - 12.706204736 * 0.1 / 1.0) < 1e-6  # t(0.975, 1) * sd / sqrt(n)


@pytest.mark.slow
def test_reproduce_runs_the_whole_pipeline_and_reuses_its_cache(tmp_path):
    out = tmp_path / "report"
    args = ["reproduce", "--quick", "--per-split", "2,1,1", "--epochs", "3", "--workers", "1",
            "--fresh", "1", "--out", str(out)]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    md = (out / "REPORT.md").read_text()
    for heading in ("Table 5.1", "Table 5.2", "Table 6.1", "Table 6.2", "Table 6.3", "Table 6.4",
                    "Table 8.1", "Table 8.2", "Table 8.3", "Table 8.4", "The headline",
                    "Social-navigation metrics", "Table 8.5", "Glossary"):  # fmt: skip
        assert heading in md, heading
    assert "no `--people PATH`" in md  # the real-people stages: skipped, and said
    assert "thesis expert" in md and "0.924" in md  # the thesis's A expert figure, beside ours
    # every trained model is kept under its thesis name
    names = {p.name.split(".")[0] for p in (out / "models").iterdir()}
    for stem in ("policy-KL-mlp3", "policy-AB-mlp5", "predictor-paths-mlp5",
                 "collision-collision-mlp2", "collision-collision-mlp2-visited",
                 "policy-D-mlp3-wide", "policy-D-mlp3-wide-dagger",
                 "policy-KL-mlp3-wide-dagger-canopies"):  # fmt: skip
        assert stem in names
    results = json.loads((out / "results.json").read_text())
    evaluated = {(r["env_type"], r["controller"]) for r in results["summary"]}
    for t in ("A", "B", "D", "L", "M", "C", "Lab"):
        assert (t, "expert") in evaluated and (t, "mlp5") in evaluated
    assert all(0.0 <= r["mean_metric"] <= 1.0 for r in results["episodes"])
    # our variant is chosen per type on the validation environments, never on the test ones
    assert {r["part"] for r in results["episodes"]} == {"test"}
    assert {s["stage"] for s in results["validation"]} == {"AB", "D", "KL", "Lab"}
    for stage, types in (("AB", "AB"), ("D", "D"), ("KL", "LMC"), ("Lab", ["Lab"])):
        assert set(results["chosen"][stage]) == set(types)
    assert all("success_rate" in s and "contacts_person" in s for s in results["summary"])
    # the KL policy taught among C too: chosen apart on C only, never as ours
    among = "mlp3-wide-dagger-canopies"
    assert set(results["chosen_by"]["KL"]["among"]) == {"C"}
    assert results["chosen_by"]["KL"]["among"]["C"].startswith(among)
    assert not any(r.startswith(among) for by in results["chosen_by"].values()
                   for kind in ("alone", "filtered") for r in by[kind].values())  # fmt: skip
    assert "taught among it too" in md and ("C", among + " + safety filter") in evaluated
    # the robustness study: every stage under the six conditions (the last two with the world
    # sensed on board), one test env per type
    robust = results["robustness"]
    assert {r["conditions"] for r in robust} == {
        "ideal",
        "quadrotor+mocap",
        "quadrotor+mocap+gusts",
        "ardrone+onboard",
        "quadrotor+mocap+gusts+seen",
        "ardrone+onboard+seen",
    }
    assert {r["stage"] for r in robust} == {"AB", "D", "KL", "Lab"}
    assert all(r["episodes"] == 1 for r in robust) and results["real"] is None
    # the DAgger policies' runs carry their own names (not their networks')
    for name in ("mlp3-dagger", "mlp3-wide-dagger"):
        assert {r["controller_name"] for r in results["episodes"]
                if r["controller"] == name} == {name}  # fmt: skip
    # the detector taught the visited states: its variant rows, and what it was taught
    visited = results["learning"]["collision-visited"]
    assert visited["visited"]["episodes"] == 2 * 2 * 6  # 2 rounds x 2 envs x 6 types with train
    # the variants are the wide DAgger policy's (t = "Lab", any type)
    assert (t, "mlp3-wide-dagger w/ visited-state detector") in evaluated
    assert "mlp3-wide-dagger" in md and "mlp3-wide" in md.split("Table 6.1")[1]
    assert "taught the states the policies visit" in md
    # the headline's rows on one fresh environment per type, with their contact rates
    fresh = {(r["stage"], r["env_type"], r["controller"]): r for r in results["fresh"]}
    for stage, types in (("AB", "AB"), ("D", "D"), ("KL", "LMC"), ("Lab", ["Lab"])):
        for t in types:
            for row in ("expert", "mlp3", results["chosen_by"][stage]["alone"][t]):
                assert fresh[(stage, t, row)]["episodes"] == 1, (stage, t, row)
    assert "Contact rates on fresh environments" in md and (out / "fresh_contacts.png").is_file()
    assert (out / "index.html").read_text().count("<table>") >= 8
    assert list((out / "replays").glob("*.html"))
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0
    assert "(0 recorded now)" in again.stderr
    assert "trained" not in again.stderr and "flown" not in again.stderr  # all from the cache


def test_reproduce_refuses_bad_settings(tmp_path):
    result = CliRunner().invoke(app, ["reproduce", "--quick", "--per-split", "2,x", "--out",
                                      str(tmp_path)])  # fmt: skip
    assert result.exit_code == 1
    assert "--per-split" in result.stderr


def test_policy_stages_in_parallel_processes_train_the_same_models_as_one_by_one(tmp_path):
    """Two stages' policies in two worker processes are bit for bit the ones trained here."""
    from nasfm.episodes.record import RecordJob, record_many
    from nasfm.learn.models import load_model
    from nasfm.pipeline.learning import Place, policy_stages
    from nasfm.pipeline.settings import ReproduceSettings

    demos = tmp_path / "demos"
    jobs = [RecordJob(t, 1, 0, demos / t / "train") for t in ("A", "D")]  # AB: A alone
    record_many(jobs, workers=1)
    weights = {}
    for workers in (1, 2):
        out = tmp_path / f"run{workers}"
        settings = ReproduceSettings(out=out, quick=True, epochs=2)
        place = Place(settings, out / "cache", out / "models", lambda m: None)
        keys = {st: {"stage": st} for st in ("AB", "D")}
        result = policy_stages(place, demos, None, keys, Runner(place.cache, workers, place.log))
        assert sorted(result) == ["AB", "D"]
        weights[workers] = {
            Path(f).name: load_model(f).module.state_dict()
            for r in result.values()
            for name, f in r["files"].items()
            if name.startswith("mlp")
        }
    assert sorted(weights[1]) == sorted(weights[2]) and len(weights[1]) == 6  # 3 MLPs x 2
    for name, state in weights[1].items():
        for k, v in state.items():
            assert torch.equal(v, weights[2][name][k]), (name, k)


def test_the_closed_loop_flies_its_uncached_rows_in_parallel_and_gets_the_same_rows(
    tmp_path, monkeypatch
):
    """Rows not yet cached fly in two worker processes first: the same rows as one by one."""
    import nasfm.pipeline.closed_loop as loop
    from nasfm.evaluation.controllers import parse_controller

    monkeypatch.setattr(loop, "POLICY_STAGES", ("Lab",))
    cheap = {n: parse_controller(n) for n in ("asfm", "follow")}  # the expert takes longer
    monkeypatch.setattr(loop, "stage_controllers", lambda stage, folder: cheap)

    def run(workers, cache):
        runner = Runner(cache, workers, lambda _m: None)
        out = loop.closed_loop(0, tmp_path, tmp_path / f"ep{workers}", (1, 1), {}, runner)
        return json.dumps(out["test"], sort_keys=True)  # NaN == NaN as text

    alone, parallel = run(1, tmp_path / "alone"), run(2, tmp_path / "parallel")
    assert len(json.loads(alone)) == 2  # asfm and follow on one Lab environment
    assert parallel == alone
    assert len(list((tmp_path / "parallel").glob("evaluate-Lab-*.json"))) == 2  # test rows

    def boom(*args, **kwargs):
        raise AssertionError("flown again")

    monkeypatch.setattr(loop, "evaluate", boom)  # all cached now: nothing may fly again
    assert run(2, tmp_path / "parallel") == alone


def test_a_run_under_realistic_flight_records_and_evaluates_under_it(tmp_path, monkeypatch):
    """``reproduce --flight``: the demonstrations and the closed-loop rows fly its conditions,
    and every cache key of the run names them (an ideal run keeps its keys)."""
    import nasfm.pipeline.closed_loop as loop
    from nasfm.evaluation.controllers import parse_controller
    from nasfm.pipeline.learning import record_jobs
    from nasfm.pipeline.reproduce import _Run
    from nasfm.pipeline.settings import ReproduceSettings
    from nasfm.sim.conditions import IDEAL, PRESETS

    cond = PRESETS["quadrotor+mocap"]
    settings = ReproduceSettings(out=tmp_path, quick=True, conditions=cond)
    assert {j.conditions for j in record_jobs(settings, tmp_path / "demos")} == {cond}
    assert _Run(settings, print).learn_key["conditions"] == cond.model_dump(mode="json")
    assert "conditions" not in _Run(ReproduceSettings(out=tmp_path), print).learn_key

    monkeypatch.setattr(loop, "POLICY_STAGES", ("Lab",))
    cheap = {"follow": parse_controller("follow")}
    monkeypatch.setattr(loop, "stage_controllers", lambda stage, folder: cheap)
    rows = {}
    for c in (IDEAL, cond):
        runner = Runner(tmp_path / "cache" / c.flight, 1, lambda _m: None)
        out = loop.closed_loop(0, tmp_path, tmp_path / c.flight, (1, 1), {}, runner,
                               conditions=c)  # fmt: skip
        (rows[c.flight],) = out["test"]
    assert rows["quadrotor"]["mean_distance_m"] != rows["ideal"]["mean_distance_m"]
