"""Controllers by name: the rows a stage's table compares, from the files of a model folder."""

from __future__ import annotations

import pytest

from nasfm.control.expert import ExpertController
from nasfm.control.safety import SafetyFilter
from nasfm.evaluation.controllers import (
    FILTERED_EXPERT,
    BaselineSpec,
    best_policy,
    is_learned,
    parse_controller,
    stage_controllers,
)
from nasfm.learn.learned import LearnedSpec
from nasfm.pipeline.reproduce import ReproduceSettings


def _folder(tmp_path, models):
    for m in models:
        (tmp_path / f"policy-KL-{m}.npz").write_bytes(b"")
    (tmp_path / "policy-AB-mlp5.npz").write_bytes(b"")  # another stage's: not a row
    return tmp_path


def test_every_policy_of_the_stage_is_a_row_and_the_best_gets_the_variants(tmp_path):
    rows = stage_controllers("KL", str(_folder(tmp_path, ("mlp3", "mlp5", "mlp3-dagger"))))
    assert list(rows)[:3] == ["expert", "asfm", "follow"]
    assert [r for r in rows if r in ("mlp3", "mlp5", "mlp3-dagger")] == [
        "mlp3", "mlp5", "mlp3-dagger"
    ]  # fmt: skip
    assert "mlp3-dagger + safety filter" in rows and "mlp5 + safety filter" not in rows
    spec = rows["mlp3-dagger w/o collision override + safety filter"]
    assert isinstance(spec, LearnedSpec) and spec.safety and spec.collision == "off"
    assert spec.policy == "policy-KL-mlp3-dagger"
    baselines = ("expert", "asfm", "follow", FILTERED_EXPERT)
    assert list(rows)[3] == FILTERED_EXPERT and not is_learned(FILTERED_EXPERT)
    assert all(is_learned(r) for r in rows if r not in baselines)


def test_a_baseline_flies_over_the_safety_filter_when_asked():
    spec = parse_controller("expert,safety=on")
    assert spec == BaselineSpec("expert", safety=True) and spec.key == "expert,safety=on"
    built = spec.build()
    assert isinstance(built, SafetyFilter) and isinstance(built.inner, ExpertController)
    plain = parse_controller("expert")
    assert plain.key == "expert" and isinstance(plain.build(), ExpertController)  # cache keys kept
    assert parse_controller("expert,safety=off") == plain
    assert parse_controller("asfm:my,params.yaml") == BaselineSpec("asfm:my,params.yaml")
    with pytest.raises(ValueError, match="safety= takes on or off"):
        parse_controller("follow,safety=yes")
    with pytest.raises(ValueError, match="unknown controller 'expet'"):
        parse_controller("expet,safety=on")
    assert stage_controllers("KL", None)[FILTERED_EXPERT] == spec
    # The robustness study flies no ablations, and no filtered expert either.
    assert FILTERED_EXPERT not in stage_controllers("KL", None, ablations=False)


def test_the_noise_injected_dagger_variant_is_preferred_and_named_so(tmp_path):
    folder = _folder(tmp_path, ("mlp3", "mlp3-dagger", "mlp3-dagger-dart"))
    rows = stage_controllers("KL", str(folder))
    assert "mlp3-dagger-dart + safety filter" in rows and "mlp3-dagger + safety filter" not in rows
    assert best_policy(["mlp3", "mlp5"]) == "mlp5"
    assert best_policy(["mlp3-dagger", "mlp3-dagger-dart"]) == "mlp3-dagger-dart"
    assert best_policy(["mlp3-dagger", "mlp3-wide", "mlp3-wide-dagger"]) == "mlp3-wide-dagger"
    assert ReproduceSettings().dagger_variant() == "mlp3-dagger"
    assert ReproduceSettings(dart=0.5).dagger_variant() == "mlp3-dagger-dart"
    assert ReproduceSettings().dagger_variant("mlp3-wide") == "mlp3-wide-dagger"


def test_each_dagger_fine_tuning_takes_the_same_gradient_steps():
    """400 epochs: fine-tunings of 100 epochs of the demonstrations, however large the
    aggregate; never below one epoch."""
    s = ReproduceSettings()
    assert s.dagger_epochs == 100
    assert [s.finetune_epochs(1000, n) for n in (1000, 2000, 3000, 4000, 5000)] == [
        100, 50, 33, 25, 20]  # fmt: skip
    assert s.finetune_epochs(10, 10**6) == 1
    assert ReproduceSettings(quick=True).finetune_epochs(500, 1500) == 2  # 30 // 4 = 7 -> 2.33


def test_the_visited_state_detector_variants_come_with_its_file(tmp_path):
    folder = _folder(tmp_path, ("mlp3", "mlp3-dagger"))
    assert not any("visited" in r for r in stage_controllers("KL", str(folder)))
    (folder / "collision-collision-mlp2-visited.npz").write_bytes(b"")
    rows = stage_controllers("KL", str(folder))
    spec = rows["mlp3-dagger w/ visited-state detector"]
    assert spec.collision == "mlp2-visited" and not spec.safety
    assert rows["mlp3-dagger w/ visited-state detector + safety filter"].safety
    assert "mlp3 w/ visited-state detector" not in rows  # the best policy's variant only


def test_a_policy_taught_among_a_test_type_flies_beside_ours_and_is_never_chosen_as_ours(
    tmp_path,
):
    from nasfm.pipeline.closed_loop import _among, choose, ours
    from nasfm.stages import STAGES, among_variants

    among = "mlp3-wide-dagger-canopies"
    v = among_variants()[among]
    (stage,) = v.stages
    # taught among test types of its stage that it does not train on: the thesis's unseen ones
    assert set(v.types) <= set(STAGES[stage].eval_types) - set(STAGES[stage].train_types)
    rows = stage_controllers("KL", str(_folder(tmp_path, ("mlp3", "mlp3-wide-dagger", among))))
    assert [r for r in rows if r.startswith(among)] == [
        among, among + " w/o collision override", among + " + safety filter"
    ]  # fmt: skip
    assert rows[among + " w/o collision override"].collision == "off"
    assert rows[among + " + safety filter"].safety
    assert rows[among].policy == f"policy-KL-{among}"
    # the variants of ours stay the wide DAgger policy's
    assert "mlp3-wide-dagger + safety filter" in rows
    assert is_learned(among) and not ours(among) and not ours(among + " + safety filter")
    assert ours("mlp3-wide-dagger") and not ours("expert")
    # the rows the study flies (no ablations): the policy alone
    plain = stage_controllers("KL", str(tmp_path), ablations=False)
    assert among in plain and among + " + safety filter" not in plain

    def s(t, row, metric):
        return {"env_type": t, "controller": row, "success_rate": 1.0, "mean_metric": metric}

    val = [s("C", "mlp3-wide-dagger", 0.90), s("C", among, 0.95), s("M", among, 0.99),
           s("M", "mlp3-wide-dagger", 0.97)]  # fmt: skip
    assert choose(val, ours) == {"C": "mlp3-wide-dagger", "M": "mlp3-wide-dagger"}
    assert _among(val) == {"C": among}  # M: not a type it was taught among
