"""Flying under conditions: flight model, sensing and wind threaded through the rollout."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.cli._common import FLIGHT_NAMES, SENSING_NAMES, WIND_NAMES
from nasfm.control import make_controller
from nasfm.evaluation.robustness import (
    HOLD_SETTLE_S,
    HOLD_WAIT_S,
    HOLD_WALK_M,
    flight_symptoms,
    hold_specs,
    robustness,
    robustness_summary,
    wait_spans,
)
from nasfm.pipeline.runner import Runner
from nasfm.sim import conditions
from nasfm.sim.conditions import (
    IDEAL,
    PRESETS,
    STUDY_PRESETS,
    Conditions,
    Disturbances,
    parse_conditions,
)
from nasfm.sim.flight import FLIGHT_MODELS
from nasfm.sim.rollout import rollout
from nasfm.sim.sensing import PeopleFrame, SensingMode, SensingParams
from nasfm.sim.state import from_specs
from nasfm.sim.wind import WindMode, WindParams
from nasfm.world.generate import generate
from nasfm.world.geometry import clearance, solids_of
from nasfm.world.spec import save_env
from test_store import assert_same_episode, make_episode

runner = CliRunner()


class Seeing:
    """Commands a constant acceleration and keeps what it saw of the drone."""

    name = "seeing"

    def __init__(self, accel=(0.0, 0.0, 0.0)) -> None:
        self.accel = np.asarray(accel, dtype=np.float64)
        self.seen: list[np.ndarray] = []

    def reset(self, world) -> None:
        self.seen = []

    def act(self, world) -> np.ndarray:
        self.seen.append(world.drone_pos.copy())
        return np.tile(self.accel, (world.batch_size, 1))


def _specs(kind="K", n=2, time_limit=2.0):
    return [generate(kind, i, 0).model_copy(update={"time_limit": time_limit}) for i in range(n)]


# ----------------------------------------------------------------------------- parsing


def test_the_command_line_names_are_the_models_and_presets():
    assert set(FLIGHT_NAMES) == set(FLIGHT_MODELS) | set(PRESETS)
    assert tuple(conditions.SENSING_NAMES) == SENSING_NAMES
    assert {m for m, *_ in conditions.SENSING_NAMES.values()} == set(SensingMode)
    assert tuple(m.value for m in WindMode) == WIND_NAMES


def test_parse_conditions_names_presets_and_refuses_what_does_not_fly():
    assert parse_conditions() == IDEAL and IDEAL.is_ideal and IDEAL.label == "ideal"
    assert parse_conditions("quadrotor+mocap+gusts") == PRESETS["quadrotor+mocap+gusts"]
    c = parse_conditions("quadrotor", "mocap", "gusts")
    assert c == PRESETS["quadrotor+mocap+gusts"]  # the preset is the same thing spelt out
    assert c.label == "quadrotor + mocap + gusts + 1-step latency" and not c.is_ideal
    assert parse_conditions("ardrone", "onboard", latency=3).sensing.command_latency == 3
    assert parse_conditions("quadrotor").sensing.command_latency == 0
    assert parse_conditions("quadrotor", wind="steady").wind.mean == (2.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown flight model 'helicopter'"):
        parse_conditions("helicopter")
    with pytest.raises(ValueError, match="unknown sensing 'gps'"):
        parse_conditions("quadrotor", "gps")
    with pytest.raises(ValueError, match="unknown wind 'storm'"):
        parse_conditions("quadrotor", wind="storm")
    with pytest.raises(ValueError, match="ideal point mass"):
        parse_conditions("ideal", wind="gusts")
    # a preset names every part; a name given beside it overrides that part alone
    over = parse_conditions("ardrone+onboard", sensing="mocap")
    assert over == PRESETS["ardrone+onboard"].model_copy(
        update={"sensing": SensingParams(mode=SensingMode.MOCAP, command_latency=1)}
    )
    with pytest.raises(ValueError, match="wind needs a flight model with drag"):
        Conditions(wind=WindParams(mode=WindMode.STEADY, mean=(1.0, 0.0, 0.0)))


# ----------------------------------------------------------------------------- rollout


def test_ideal_conditions_change_nothing():
    specs = _specs("Lab", 2, 3.0)
    plain = rollout(specs, make_controller("follow"))
    under = rollout(specs, make_controller("follow"), conditions=parse_conditions())
    for a, b in zip(plain, under, strict=True):
        assert_same_episode(a, b)


def test_the_controller_sees_the_sensed_drone_and_the_episode_keeps_the_truth():
    specs = _specs("K", 1, 2.0)
    exact, mocap, onboard = Seeing(), Seeing(), Seeing()
    (e0,) = rollout(specs, exact)
    (e1,) = rollout(specs, mocap, conditions=Conditions(sensing=SensingParams(mode="mocap")))
    onboard_c = Conditions(sensing=SensingParams(mode="onboard", drift_h=0.5))
    (e2,) = rollout(specs, onboard, conditions=onboard_c)
    for ep in (e1, e2):  # the drone flies the same (hover command): the truth is recorded
        np.testing.assert_array_equal(ep.drone_pos, e0.drone_pos)
    truth = e0.drone_pos[: len(exact.seen)]
    np.testing.assert_array_equal(np.concatenate(exact.seen), truth)
    err_mocap = np.abs(np.concatenate(mocap.seen) - truth)
    assert 0 < err_mocap.max() < 0.01  # mm noise (and a held sample on a dropout)
    drift = np.linalg.norm(np.concatenate(onboard.seen)[:, :2] - truth[:, :2], axis=1)
    assert drift[-1] > 0.05 and drift[0] < drift[-1]  # a random walk away from the truth


class Planner:
    """Hovers and keeps the models the rollout asks it to plan with."""

    name = "planner"

    def __init__(self) -> None:
        self.models: list = []

    def plan_with(self, model) -> None:
        self.models.append(model)

    def reset(self, world) -> None:
        pass

    def act(self, world):
        return np.zeros((world.batch_size, 3))


def test_a_planner_is_told_the_model_it_flies():
    """The rollout tells a planning controller the flight model flown; the expert plans through
    its planner: the AR.Drone's own (its lag), the point mass for the ideal drone and for the
    quadrotor (with the vehicle's limits)."""
    specs = _specs("K", 1, 0.5)
    seen = {}
    for name in ("ideal", "quadrotor+mocap", "ardrone+onboard"):
        planner = Planner()
        rollout(specs, planner, conditions=PRESETS[name])
        (seen[name],) = planner.models
    assert type(seen["ideal"]).__name__ == "IdealFlight"
    assert type(seen["quadrotor+mocap"]).__name__ == "QuadrotorFlight"
    assert type(seen["ardrone+onboard"]).__name__ == "ARDroneFlight"
    assert type(seen["quadrotor+mocap"].planner()).__name__ == "IdealFlight"
    expert = make_controller("expert")
    rollout(specs, expert, conditions=PRESETS["ardrone+onboard"])
    assert type(expert.flight).__name__ == "ARDroneFlight"
    rollout(specs, expert, conditions=PRESETS["quadrotor+mocap"])
    assert type(expert.flight).__name__ == "IdealFlight"
    rollout(specs, expert)  # the same expert, back in the ideal simulator
    assert type(expert.flight).__name__ == "IdealFlight"


def test_the_command_arrives_latency_steps_late():
    specs = _specs("K", 1, 1.0)
    c = Conditions(sensing=SensingParams(command_latency=2))
    (ep,) = rollout(specs, Seeing((0.5, 0.0, 0.0)), conditions=c)
    assert not ep.drone_acc[:2].any()  # hover until the first command arrives
    np.testing.assert_allclose(ep.drone_acc[2:-1, 0], 0.5)
    (now,) = rollout(specs, Seeing((0.5, 0.0, 0.0)))
    np.testing.assert_allclose(now.drone_acc[:-3], ep.drone_acc[2:-1])


def test_conditions_are_batch_independent():
    specs = _specs("Lab", 2, 2.0)
    c = PRESETS["quadrotor+mocap+gusts"]
    together = rollout(specs, make_controller("follow"), conditions=c)
    for spec, ep in zip(specs, together, strict=True):
        (alone,) = rollout([spec], make_controller("follow"), conditions=c)
        assert_same_episode(ep, alone)


def test_wind_blows_a_hovering_quadrotor_downwind():
    specs = _specs("K", 1, 2.0)
    still = parse_conditions("quadrotor")
    windy = parse_conditions("quadrotor", wind="steady")
    (a,) = rollout(specs, Seeing(), conditions=still)
    (b,) = rollout(specs, Seeing(), conditions=windy)
    assert np.abs(a.drone_pos[-1] - a.drone_pos[0]).max() < 0.05  # hover holds in still air
    assert b.drone_pos[-1, 0] - a.drone_pos[-1, 0] > 0.1  # pushed along +x
    with pytest.raises(ValueError, match="flight 'quadrotor' given with conditions"):
        rollout(
            specs,
            Seeing(),
            flight=FLIGHT_MODELS["quadrotor"](),
            conditions=PRESETS["ardrone+onboard"],
        )


# ----------------------------------------------------------------------------- symptoms


def test_wait_spans_keep_long_enough_standing():
    speed = np.array([1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 0], dtype=float)
    assert wait_spans(speed, dt=1.0, min_wait_s=3.0) == [(1, 4), (8, 12)]
    assert wait_spans(np.zeros(5), dt=0.5, min_wait_s=2.0) == [(0, 5)]
    assert wait_spans(np.ones(5), dt=0.5) == []


def test_flight_symptoms_known_answers():
    base = make_episode(frames=300)
    dt = base.dt
    comp = base.people_pos.copy()
    comp[100:250, 0] = comp[100, 0]  # the companion stands 5 s
    vel = np.gradient(comp, dt, axis=0)
    vel[100:250, 0] = 0.0
    drone = base.drone_pos.copy()
    drone[:, 2] = 2.0  # 0.2 m under the 2.2 m cruise height
    settle = round(1.5 / dt)
    drone[100:250, :2] = drone[100, :2]
    drone[100 + settle : 250, 0] += np.linspace(0.0, 0.25, 250 - 100 - settle)  # a slow drift
    ep = dataclasses.replace(base, drone_pos=drone, people_pos=comp, people_vel=vel)
    (s,) = flight_symptoms([ep])
    assert s["height_error_m"] == pytest.approx(0.2)
    assert s["wait_drift_m"] == pytest.approx(0.25)
    clear = clearance(solids_of([ep.env]), drone[None], vertical=False)
    assert s["min_clearance_m"] == pytest.approx(clear.min())
    short = dataclasses.replace(ep, drone_pos=drone[:120], people_pos=comp[:120],
                                people_vel=vel[:120], drone_vel=ep.drone_vel[:120],
                                drone_acc=ep.drone_acc[:120], contact=ep.contact[:120])  # fmt: skip
    both = flight_symptoms([short, ep])  # padded in one batch: the same as alone
    assert both[1] == s
    assert both[0] == pytest.approx(flight_symptoms([short])[0], nan_ok=True)
    assert np.isnan(both[0]["wait_drift_m"])  # its wait is cut short


def test_the_hold_test_stands_the_companion_in_the_open_and_asfm_holds_still():
    (spec,) = hold_specs([0], seed=7)
    assert spec.bots == [] and spec.companion.wait == [HOLD_WAIT_S, 0.0]
    start, (stop, end) = np.array(spec.companion.position), np.array(spec.companion.goals)
    assert np.linalg.norm(stop - start) == pytest.approx(HOLD_WALK_M)
    assert np.linalg.norm(end - stop) == pytest.approx(HOLD_WALK_M)
    rows = robustness([spec], {"asfm": lambda: make_controller("asfm")}, {"ideal": IDEAL},
                      settle_s=HOLD_SETTLE_S)  # fmt: skip
    (row,) = rows
    assert row["outcome"] == "REACHED" and row["contacts"] == 0
    assert row["duration_s"] > HOLD_WAIT_S + 2 * HOLD_WALK_M / spec.companion.speed - 0.5
    # the wait is seen (the drift is a number) and a force-based controller holds still
    assert 0.0 <= row["wait_drift_m"] < 0.05


def test_robustness_rows_and_ratio_to_ideal():
    specs = _specs("K", 2, 2.0)
    conds = {"ideal": IDEAL, "quadrotor+mocap": PRESETS["quadrotor+mocap"]}
    rows = robustness(specs, {"follow": lambda: make_controller("follow")}, conds)
    assert len(rows) == 4 and {r["conditions"] for r in rows} == set(conds)
    summary = {s["conditions"]: s for s in robustness_summary(rows)}
    assert summary["ideal"]["ratio_to_ideal"] == 1.0
    real = summary["quadrotor+mocap"]
    assert real["ratio_to_ideal"] == pytest.approx(
        real["mean_metric"] / summary["ideal"]["mean_metric"]
    )
    for key in ("height_error_m", "min_clearance_m", "episodes_with_contact"):
        assert key in real


# ----------------------------------------------------------------------------- command line


def test_simulate_flies_under_the_named_conditions(tmp_path):
    env = tmp_path / "k.yaml"
    save_env(_specs("K", 1, 1.0)[0], env)
    ok = runner.invoke(app, ["simulate", str(env), "--flight", "quadrotor+mocap", "--json"])
    assert ok.exit_code == 0, ok.output
    assert json.loads(ok.stdout)["conditions"] == "quadrotor + mocap + 1-step latency"
    plain = runner.invoke(app, ["simulate", str(env), "--json"])
    assert "conditions" not in json.loads(plain.stdout)
    bad = runner.invoke(app, ["simulate", str(env), "--wind", "gusts"])
    assert bad.exit_code == 1
    assert bad.stderr.strip().splitlines() == [
        "error: --wind gusts: the ideal point mass obeys its command whatever the air does; "
        "use --flight quadrotor or ardrone"
    ]
    unknown = runner.invoke(app, ["simulate", str(env), "--flight", "blimp"])
    assert unknown.exit_code == 2 and "is not one of ideal" in unknown.output


# ----------------------------------------------------------------------------- report


def _summary_row(t, controller, conditions, metric, ratio, contacts):
    return {"stage": "KL", "env_type": t, "controller": controller, "conditions": conditions,
            "episodes": 2, "mean_metric": metric, "ci95": 0.01, "ratio_to_ideal": ratio,
            "episodes_with_contact": contacts, "frac_in_personal_space": 0.0,
            "mean_distance_m": 1.5, "height_error_m": 0.1, "wait_drift_m": float("nan"),
            "min_clearance_m": 0.8}  # fmt: skip


def test_table_8_5_says_which_targets_are_met(tmp_path):
    from nasfm.report.robustness import robustness_section, targets_met

    gusts = "quadrotor+mocap+gusts"
    summary = [
        _summary_row("L", "expert", "ideal", 0.95, 1.0, 0),
        _summary_row("L", "mlp3", "ideal", 0.9, 1.0, 0),
        _summary_row("M", "mlp3", "ideal", 0.9, 1.0, 0),
        _summary_row("L", "mlp3", gusts, 0.85, 0.944, 0),
        _summary_row("M", "mlp3", gusts, 0.85, 0.944, 0),
        _summary_row("L", "mlp5", gusts, 0.89, 0.99, 1),  # a contact: not met
        _summary_row("L", "mlp3", "ardrone+onboard", 0.5, 0.55, 0),
        _summary_row("L", "expert", gusts, 0.95, 1.0, 0),  # not learned: never counts
        # keeps its ideal score in gusts, but that score is a wreck (< half the expert's)
        _summary_row("L", "linear", "ideal", 0.02, 1.0, 0),
        _summary_row("L", "linear", gusts, 0.03, 1.5, 0),
        # flawless, but flown on L only (one stage's variant): not met "on every type"
        _summary_row("L", "mlp3-dagger", "ideal", 0.9, 1.0, 0),
        _summary_row("L", "mlp3-dagger", gusts, 0.9, 1.0, 0),
    ]
    assert targets_met(summary, gusts, 0.9) == ["mlp3"]
    assert targets_met(summary, "ardrone+onboard", 0.8) == []
    md = "\n".join(robustness_section(tmp_path, summary))
    assert "met by `mlp3`" in md and "**not met** by any learned row" in md
    assert md.count("| L | mlp3 |") == 3 and "### Stage KL" in md
    assert (tmp_path / "figures" / "robustness.png").read_bytes()[:4] == b"\x89PNG"
    empty = "\n".join(robustness_section(tmp_path, []))
    assert "no robustness study" in empty


def test_table_8_5_says_whether_the_drone_holds_while_its_person_stands(tmp_path):
    from nasfm.report.robustness import drift_met, robustness_section, targets_met

    ard = "ardrone+onboard"

    def hold(controller, drift, stage="KL"):
        row = _summary_row("hold", controller, ard, 0.9, 0.3, 0)
        return row | {"stage": stage, "wait_drift_m": drift}

    summary = [
        _summary_row("L", "mlp3", "ideal", 0.9, 1.0, 0),
        _summary_row("L", "mlp3", ard, 0.8, 0.89, 0),
        hold("expert", 0.9),
        hold("asfm", 0.7),
        hold("mlp3", 0.25),
        hold("mlp5", 0.45),
        hold("mlp3", 0.35, stage="Lab"),  # the worst stage counts
    ]
    # the hold rows are no environment type of the metric target (ratio 0.3 there)
    assert targets_met(summary, ard, 0.8) == ["mlp3"]
    assert drift_met(summary, ard) == ([], {"expert": 0.9, "asfm": 0.7, "mlp3": 0.35,
                                            "mlp5": 0.45})  # fmt: skip
    md = "\n".join(robustness_section(tmp_path, summary))
    assert "**not met**: the least is 0.35 m (`mlp3`) (expert 0.90 m, asfm 0.70 m)" in md
    summary[-1]["wait_drift_m"] = 0.2
    assert drift_met(summary, ard)[0] == ["mlp3"]
    assert "met by `mlp3`" in "\n".join(robustness_section(tmp_path, summary))


def test_the_study_flies_each_policy_with_and_without_the_safety_filter(tmp_path, monkeypatch):
    import deploy_models
    from nasfm.pipeline.robustness import robustness_by_stage, robustness_rows, study_controllers

    models = deploy_models.train(tmp_path / "models")
    rows = study_controllers("KL", models, quick=True)
    assert list(rows) == ["expert", "asfm", "follow", "mlp3", "mlp3 + safety filter",
                          "expert-sensed"]  # fmt: skip
    assert rows["mlp3 + safety filter"].safety and not rows["mlp3"].safety
    assert list(study_controllers("AB", models, quick=True)) == ["expert", "asfm", "follow",
                                                                 "expert-sensed"]  # fmt: skip
    ours = tmp_path / "ours"
    shutil.copytree(models, ours)
    shutil.copy(ours / "policy-KL-mlp3.npz", ours / "policy-KL-mlp3-dagger.npz")
    detector = ours / "collision-collision-mlp2.npz"
    shutil.copy(detector, detector.with_name("collision-collision-mlp2-visited.npz"))
    visited = study_controllers("KL", ours, quick=True)
    ours_row = "mlp3-dagger w/ visited-state detector"
    assert list(visited)[3:] == ["mlp3", "mlp3 + safety filter", ours_row,
                                 ours_row + " + safety filter", "expert-sensed"]  # fmt: skip
    assert visited["mlp3"].collision is None  # the thesis's method keeps the thesis's detector
    spec = visited["mlp3-dagger w/ visited-state detector + safety filter"]
    assert spec.collision == "mlp2-visited" and spec.safety

    import nasfm.pipeline.robustness as study

    calls = []
    fly = study._flown

    def flown_only_follow(groups, name, build, label, tests):
        calls.append((label, name, tuple(tests)))
        return fly(groups, name, build, label, tests) if name == "follow" else [[] for _ in tests]

    monkeypatch.setattr(study, "_flown", flown_only_follow)
    flown = robustness_rows(0, models, 1, True, {}, Runner(tmp_path / "cache", 1, lambda _m: 0))
    # AB, D, KL, Lab: conditions x controllers on the stage's types; AB's in the hold test;
    # the sensed expert under the on-board presets and ideal only
    n, sensed = len(STUDY_PRESETS), 1 + sum(c.sensing.on_board for c in STUDY_PRESETS.values())
    assert sum(len(t) for *_, t in calls) == n * (3 + 3 + 5 + 3) + n * 3 + sensed * (4 + 1)
    # one batch per (conditions, controller): a baseline's rows of every stage and test
    # together, KL's policy (the only one here) alone and over the filter
    assert len(calls) == n * (3 + 2) + sensed
    assert all(len(t) == 5 for _, name, t in calls if not name.startswith("mlp3"))
    summary = robustness_by_stage(flown)
    assert {s["env_type"] for s in summary if s["stage"] == "AB"} == {"A", "B", "hold"}
    assert "hold" not in {s["env_type"] for s in summary if s["stage"] != "AB"}
    assert {s["stage"] for s in summary} == {"AB", "D", "KL", "Lab"}
    assert {s["conditions"] for s in summary} == set(STUDY_PRESETS)
    assert all(s["controller"] == "follow" for s in summary)


def test_the_study_flies_its_uncached_rows_in_parallel_and_gets_the_same_rows(
    tmp_path, monkeypatch
):
    """Rows not yet cached fly in two worker processes: the same rows as in this process."""
    import nasfm.pipeline.robustness as study

    monkeypatch.setattr(study, "POLICY_STAGES", ("Lab",))
    monkeypatch.setattr(study, "HOLD_STAGE", "Lab")  # (its hold test, to keep this one short)
    two = {k: PRESETS[k] for k in ("ideal", "quadrotor+mocap")}
    monkeypatch.setattr(study, "STUDY_PRESETS", two)

    def run(workers, cache):
        return study.robustness_rows(0, tmp_path, 1, True, {}, Runner(cache, workers, print))

    def text(rows):  # NaN == NaN as text
        return json.dumps(rows, sort_keys=True)

    alone, parallel = run(1, tmp_path / "alone"), run(2, tmp_path / "parallel")
    # two conditions x expert, asfm, follow (no models here) and the sensed expert in ideal, in
    # Lab and in the hold test
    assert len(alone) == (2 * 3 + 1) * 2 and sum(r["env_type"] == "hold" for r in alone) == 7
    assert text(parallel) == text(alone)

    def boom(*args):
        raise AssertionError(f"flown again: {args}")

    monkeypatch.setattr(study, "_flown", boom)  # all cached now: nothing may fly again
    assert text(run(2, tmp_path / "parallel")) == text(alone)


def test_record_flies_under_conditions_and_keeps_them_apart(tmp_path):
    from nasfm.episodes.record import episode_path
    from nasfm.episodes.store import load_episode

    out = tmp_path / "K"
    args = ["record", "-t", "K", "-n", "1", "-c", "follow", "-o", str(out), "-w", "1", "-q"]
    first = runner.invoke(app, [*args, "--flight", "quadrotor+mocap", "--json"])
    assert first.exit_code == 0, first.output
    (summary,) = json.loads(first.stdout)
    assert summary["conditions"] == "quadrotor + mocap + 1-step latency"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["conditions"]["flight"] == "quadrotor"
    (expected,) = rollout([generate("K", 0, 0)], make_controller("follow"),
                          conditions=PRESETS["quadrotor+mocap"])  # fmt: skip
    assert_same_episode(load_episode(episode_path(out, "K", 0)), expected)
    again = runner.invoke(app, [*args, "--flight", "quadrotor+mocap", "--json"])
    assert json.loads(again.stdout)[0]["skipped"] == 1
    other = runner.invoke(app, args)
    assert other.exit_code == 1
    assert "flown under 'quadrotor + mocap + 1-step latency', not 'ideal'" in other.stderr


def test_an_environment_file_may_name_its_conditions(tmp_path):
    from nasfm.world.spec import dump_env, load_env

    spec = _specs("K", 1, 1.0)[0]
    assert "flight" not in dump_env(spec)  # generated environments are unchanged
    env = tmp_path / "k.yaml"
    text = dump_env(spec) + "flight:\n  model: ardrone\n  sensing: onboard\n  latency: 2\n"
    env.write_text(text)
    loaded = load_env(env)
    assert loaded.flight.model == "ardrone" and load_env(env) == loaded
    ok = runner.invoke(app, ["simulate", str(env), "--json"])
    assert ok.exit_code == 0, ok.output
    assert json.loads(ok.stdout)["conditions"] == "ardrone + onboard + 2-step latency"
    given = runner.invoke(app, ["simulate", str(env), "--flight", "quadrotor", "--json"])
    flown = json.loads(given.stdout)  # the command line first, field by field
    assert flown["conditions"] == "quadrotor + onboard + 2-step latency"
    assert flown["flown"] == (f"flight quadrotor (flag --flight), sensing onboard (file {env}), "
                              f"wind none (default), latency 2 steps (file {env})")  # fmt: skip
    for block, field in (("  model: blimp\n", "flight.model"), ("  wind: gusts\n", "flight"),
                         ("  latency: -1\n", "flight.latency")):  # fmt: skip
        env.write_text(dump_env(spec) + "flight:\n" + block)
        bad = runner.invoke(app, ["simulate", str(env)])
        assert bad.exit_code == 1
        (line,) = bad.stderr.strip().splitlines()
        assert str(env) in line and field in line, line


@pytest.mark.parametrize("preset", ["quadrotor+mocap+gusts", "ardrone+onboard"])
def test_no_flight_model_leaves_the_drone_inside_an_obstacle(preset):
    from nasfm.config import SimParams

    # straight into the columns (contact after 5-6 s), then pressing on against them
    specs = [generate("Collision", i, 0).model_copy(update={"end_on_contact": False,
                                                             "time_limit": 8.0})
             for i in (0, 2)]  # fmt: skip
    episodes = rollout(specs, make_controller("straight"), conditions=PRESETS[preset])
    assert all(ep.contact.any() for ep in episodes)
    T = max(len(ep.drone_pos) for ep in episodes)
    pts = np.stack([np.pad(ep.drone_pos, ((0, T - len(ep.drone_pos)), (0, 0)), mode="edge")
                    for ep in episodes])  # fmt: skip
    gap = clearance(solids_of(specs), pts, vertical=True)
    assert gap.min() >= SimParams().collision_radius - 1e-6


def test_vehicle_overrides_are_flown_named_and_checked():
    from nasfm.sim.flight.vehicles import ARDRONE

    cond = Conditions(flight="ardrone", vehicle=(("tau_velocity", 0.6), ("drag", 0.2)))
    model = cond.flight_model()
    assert model.params.tau_velocity == 0.6 and model.params.drag == 0.2
    assert model.params.tilt_max == ARDRONE.tilt_max  # the others keep the documented values
    assert cond.label == "ardrone + vehicle tau_velocity 0.6, drag 0.2"
    assert Conditions.model_validate(json.loads(json.dumps(cond.model_dump(mode="json")))) == cond
    # a slower velocity loop: the same command, a drone that lags further behind it
    specs = _specs("K", 1, 1.0)
    (fast,) = rollout(specs, Seeing((1.0, 0.0, 0.0)), conditions=Conditions(flight="ardrone"))
    (slow,) = rollout(specs, Seeing((1.0, 0.0, 0.0)), conditions=cond)
    assert fast.drone_vel[-1, 0] > slow.drone_vel[-1, 0] + 0.05
    with pytest.raises(ValueError, match="tau_x"):
        Conditions(flight="ardrone", vehicle=(("tau_x", 1.0),))
    with pytest.raises(ValueError, match="greater than 0"):
        Conditions(flight="quadrotor", vehicle=(("mass", -1.0),))
    with pytest.raises(ValueError, match="need a flight model with a vehicle"):
        Conditions(vehicle=(("mass", 1.0),))


def test_randomised_conditions_draw_within_the_documented_ranges_and_are_seeded():
    from nasfm.sim.randomise import LATENCIES, RANGES, randomised

    for name in ("quadrotor+mocap+gusts", "ardrone+onboard"):
        cond = PRESETS[name]
        base = cond.vehicle_params()
        draws = [randomised(cond, np.random.default_rng(s)) for s in range(20)]
        assert randomised(cond, np.random.default_rng(0)) == draws[0]
        assert len({d.vehicle for d in draws}) == 20
        for d in draws:
            assert (d.flight, d.sensing.mode, d.wind) == (cond.flight, cond.sensing.mode, cond.wind)
            assert d.sensing.command_latency in LATENCIES
            for field, value in d.vehicle:
                lo, hi = RANGES[cond.flight][field]
                assert lo <= value / getattr(base, field) <= hi
        assert {d.sensing.command_latency for d in draws} == set(LATENCIES)
    with pytest.raises(ValueError, match="no vehicle to randomise"):
        randomised(IDEAL, np.random.default_rng(0))


def test_people_seen_from_the_drone_keep_the_true_geometry_under_drift():
    """onboard: the drone's estimate drifts, the people are where a world tracker puts them, so
    the seen drone-to-person vector carries the drift; onboard+camera: measured from the drone,
    the vector is the true one (exactly: no people noise), the drift shifts both."""
    world = from_specs(_specs("K", 3))
    world = world.replace(step=np.full(3, 400))
    cams = parse_conditions("ardrone", "onboard+camera")
    assert cams.sensing.people_frame is PeopleFrame.DRONE and "camera" in cams.label
    seen = {}
    for name, cond in (("world", parse_conditions("ardrone", "onboard")), ("camera", cams)):
        d = Disturbances(cond, world)
        d._sensor = dataclasses.replace(d._sensor, drift=np.full((3, 3), 0.7))  # drifted
        seen[name] = d.seen(world)
    true_rel = world.people_pos - world.drone_pos[:, None, :2]
    for name, w in seen.items():
        rel = w.people_pos - w.drone_pos[:, None, :2]
        assert np.abs(w.drone_pos - world.drone_pos).max() > 0.5  # the estimate drifted
        if name == "camera":
            np.testing.assert_allclose(rel, true_rel, atol=1e-12)
            np.testing.assert_allclose(w.people_vel - w.drone_vel[:, None, :2],
                                       world.people_vel - world.drone_vel[:, None, :2],
                                       atol=1e-12)  # fmt: skip
        else:
            np.testing.assert_array_equal(w.people_pos, world.people_pos)
            assert np.abs(rel - true_rel).max() > 0.5
