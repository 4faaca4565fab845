"""The robustness study flies a controller's rows of several stages and tests as one batch: every
episode is the same, frame for frame, as flown alone."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest

import nasfm.pipeline.robustness as study
from nasfm.control import make_controller
from nasfm.evaluation.robustness import hold_specs, robustness, robustness_batched
from nasfm.pipeline.runner import Piece, Runner
from nasfm.sim.conditions import PRESETS
from nasfm.sim.rollout import rollout
from nasfm.world.generate import split_specs

FIELDS = ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact")


def _short(specs, seconds):
    return [s.model_copy(update={"time_limit": seconds}) for s in specs]


def _text(rows):  # NaN == NaN as text
    return json.dumps(rows, sort_keys=True)


@pytest.fixture(scope="module")
def groups():
    """A hold-test environment (nobody else) and a crowded one with columns, of other
    lengths: the batch pads the people and masks the one done first."""
    return [_short(hold_specs([0], 0), 2.0), _short(split_specs(("C",), "test", 0, 1), 3.0)]


@pytest.mark.parametrize(
    ("controller", "label"),
    [
        ("expert", "ardrone+onboard+seen"),
        ("expert-sensed", "ardrone+onboard+seen"),
        ("asfm", "quadrotor+mocap+gusts"),
    ],  # fmt: skip
)
def test_a_batch_flies_every_episode_as_alone(groups, controller, label):
    cond = PRESETS[label]
    alone = [ep for g in groups for ep in rollout(g, make_controller(controller), conditions=cond)]
    together = rollout([s for g in groups for s in g], make_controller(controller),
                       conditions=cond)  # fmt: skip
    assert [len(ep.drone_pos) for ep in together] == [61, 91]
    for a, b in zip(alone, together, strict=True):
        for field in FIELDS:
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
    if controller != "asfm":
        return
    # and the study's rows of each group, its symptoms with the group's own settling time
    batched = robustness_batched(groups, controller, partial(make_controller, controller), label,
                                 cond, [3.0, 1.5])  # fmt: skip
    each = [robustness(g, {controller: partial(make_controller, controller)}, {label: cond},
                       settle_s=s) for g, s in zip(groups, [3.0, 1.5], strict=True)]  # fmt: skip
    assert _text(batched) == _text(each)


def test_the_study_batches_a_controllers_rows_and_gets_the_rows_flown_alone(tmp_path, monkeypatch):
    """The baselines' rows of two stages and the hold test fly as one batch per (conditions,
    controller); the rows equal those of every row flown alone (the study before)."""
    monkeypatch.setattr(study, "POLICY_STAGES", ("D", "Lab"))
    monkeypatch.setattr(study, "HOLD_STAGE", "Lab")
    label = "ardrone+onboard+seen"
    monkeypatch.setattr(study, "STUDY_PRESETS", {label: PRESETS[label]})
    specs_of = study._specs_of
    monkeypatch.setattr(study, "_specs_of", lambda *a: _short(specs_of(*a), 2.0))
    batches = []
    flown = study._flown
    monkeypatch.setattr(study, "_flown", lambda g, n, *a: batches.append((n, len(g))) or
                        flown(g, n, *a))  # fmt: skip

    cache = tmp_path / "alone"
    args = (str(tmp_path), 0, 1, True)
    plan = study._study_plan(0, tmp_path, 1, True, {})
    pieces = [Piece(r.entry, r.key, partial(study._study_row, cache, r, *args)) for r, _ in plan]
    alone = [r for rows in Runner(cache, 1, print).run(pieces) for r in rows]
    assert len(batches) == len(plan) == 3 * 4  # D, Lab, hold x expert, asfm, follow, sensed
    batches.clear()
    together = study.robustness_rows(0, tmp_path, 1, True, {}, Runner(tmp_path / "b", 1, print))
    assert sorted(batches) == [(n, 3) for n in sorted(("expert", "asfm", "follow",
                                                       "expert-sensed"))]  # fmt: skip
    assert _text(together) == _text(alone)
    assert sum(r["env_type"] == "hold" for r in together) == 4


def test_the_closed_loop_batches_a_baselines_rows_and_gets_the_rows_flown_alone(
    tmp_path, monkeypatch
):
    """The closed loop's (and the fresh rows') baseline rows of several stages and parts fly
    as one batch per baseline: the rows of each flown alone (the closed loop before)."""
    import nasfm.pipeline.closed_loop as loop
    from nasfm.evaluation.controllers import parse_controller

    generate = loop.generate
    monkeypatch.setattr(loop, "generate", lambda *a: _short([generate(*a)], 2.0)[0])
    batches = []
    flown = loop.rollout
    monkeypatch.setattr(loop, "rollout", lambda specs, *a, **k: batches.append(len(specs)) or
                        flown(specs, *a, **k))  # fmt: skip
    parts = [("D", "test", (("D", 0),)), ("Lab", "test", (("Lab", 0), ("Lab", 1))),
             ("Lab", "fresh", (("Lab", 7),))]  # fmt: skip
    rows = [loop.Flight(stage, part, {"stage": stage, "part": part, "row": name}, name,
                        parse_controller(name), envs)
            for name in ("asfm", "follow") for stage, part, envs in parts]  # fmt: skip
    cache = tmp_path / "alone"
    pieces = [Piece(r.entry, r.key, partial(loop._row, cache, r, 0, PRESETS["ideal"]))
              for r in rows]  # fmt: skip
    alone = Runner(cache, 1, print).run(pieces)
    assert batches == []  # (flown alone through evaluate)
    together = loop.run_rows(Runner(tmp_path / "b", 1, print), rows, 0, PRESETS["ideal"])
    assert batches == [4, 4]
    assert _text(together) == _text(alone)
    assert [len(r) for r in together] == [1, 2, 1] * 2
