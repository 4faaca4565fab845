"""The variant table: every policy variant is one row, and everything else follows from it.

A throw-away variant added as one row is trained by the pipeline's DAgger stage, flown as a
closed-loop row and named in the report, with no other edit.
"""

from __future__ import annotations

import pytest

from nasfm import stages
from nasfm.control.expert import ExpertController
from nasfm.evaluation.controllers import best_policy, is_learned, stage_controllers, taught_among
from nasfm.evaluation.evaluate import evaluate
from nasfm.learn.datasets import build_policy_dataset, save_dataset
from nasfm.learn.rl import PPOConfig
from nasfm.pipeline.learning import Place, dagger_stage
from nasfm.pipeline.rl import rl_stage
from nasfm.pipeline.runner import Runner
from nasfm.pipeline.settings import ReproduceSettings
from nasfm.report.rl import rl_section
from nasfm.report.tables import dagger_section
from nasfm.sim.rollout import rollout
from nasfm.stages import VARIANTS, Variant, among_variants, best_order, policy_models
from nasfm.world.generate import generate
from nasfm.world.splits import split_indices

PROBE = Variant("mlp3-dagger-probe", "mlp3", dagger=True, dart=False, stages=("AB",))
PROBE_RL = Variant("mlp3-dagger-probe-rl", "mlp3", rl_of=PROBE.name, stages=("AB",))


def test_the_table_gives_the_names_the_order_of_preference_and_the_runs():
    assert policy_models()[:3] == ("linear", "mlp3", "mlp5")
    assert best_order() == ("mlp3-wide-dagger-dart", "mlp3-wide-dagger", "mlp3-dagger-dart",
                            "mlp3-dagger", "mlp5")  # fmt: skip
    assert list(among_variants()) == ["mlp3-wide-dagger-canopies"]
    assert stages.robust_variant() == "mlp3-dagger-robust"
    rl = stages.rl_variants()["mlp3-dagger-rl"]  # fine-tunes the run's DAgger policy; ours
    assert list(stages.rl_variants()) == ["mlp3-dagger-rl"] and rl.rl_of == "mlp3-dagger"
    assert rl.ours and not rl.dagger and rl.staged and rl.key == "rl"
    quick = ReproduceSettings(quick=True)
    # the robust and sensed variants: off with quick
    assert [v.name for v in quick.dagger_variants("AB")] == ["mlp3-dagger", "mlp3-wide-dagger"]
    assert [v.name for v in quick.dagger_variants("KL")] == [
        "mlp3-dagger", "mlp3-wide-dagger", "mlp3-wide-dagger-canopies"]  # fmt: skip
    robust = ReproduceSettings(quick=True, robust=True)
    assert [v.name for v in robust.dagger_variants("AB")] == [
        "mlp3-dagger",
        "mlp3-dagger-robust",
        "mlp3-dagger-sensed",
        "mlp3-wide-dagger",
    ]
    full = [v.name for v in ReproduceSettings(dart=0.5).dagger_variants("D")]
    assert full == ["mlp3-dagger-dart", "mlp3-dagger-robust", "mlp3-dagger-sensed",
                    "mlp3-wide-dagger-dart"]  # fmt: skip
    assert stages.sensed_variants() == ("mlp3-dagger-sensed",)  # trained with or without noise
    assert ReproduceSettings(quick=True, dagger=0).dagger_variants("KL") == []
    # one key per DAgger entry of the learning results, as results.json has always named them
    assert {v.key for v in VARIANTS.values() if v.dagger} == {
        "dagger", "dagger_robust", "dagger_wide", "mlp3-wide-dagger-canopies",
        "mlp3-dagger-sensed"}  # fmt: skip


def test_a_variant_added_as_one_row_is_trained_flown_and_reported(tmp_path, monkeypatch):
    monkeypatch.setitem(VARIANTS, PROBE.name, PROBE)
    monkeypatch.setitem(VARIANTS, PROBE_RL.name, PROBE_RL)
    # derived from the row: a policy model, a DAgger run of stage AB only, never the best
    assert PROBE.name in policy_models() and is_learned(PROBE.name)
    assert not taught_among(PROBE.name) and PROBE.name not in best_order()
    settings = ReproduceSettings(quick=True, dagger=1, epochs=2, out=tmp_path, rl_steps=32,
                                 rl_envs=4)  # fmt: skip
    assert PROBE in settings.dagger_variants("AB") and PROBE not in settings.dagger_variants("D")

    # trained: the pipeline's DAgger stage, on a tiny stage-AB dataset
    spec = generate("A", 0, 0)
    (val,) = split_indices("A", "val", 1)  # the fit table reports the skill on val too
    episodes = rollout([spec, generate("A", val, 0)], ExpertController(), max_steps=60)
    save_dataset(build_policy_dataset("AB", episodes), tmp_path / "datasets" / "policy-AB.npz")
    place = Place(settings, tmp_path / "cache", tmp_path / "models", lambda _: None)
    (tmp_path / "models").mkdir()
    out = dagger_stage(place, "AB", None, {"probe": 1}, PROBE)
    assert out["variant"] == PROBE.name
    assert out["file"].endswith("policy-AB-mlp3-dagger-probe.npz")
    # its RL fine-tuning: the pipeline's RL stage, from the DAgger file, beside it
    learned = {("policy", "AB"): {PROBE.key: out}}
    rl_stage(place, learned, Runner(tmp_path / "cache", workers=1, log=lambda _: None))
    tuned = learned[("policy", "AB")][PROBE_RL.key]
    assert tuned["file"].endswith("policy-AB-mlp3-dagger-probe-rl.npz")
    steps = 4 * PPOConfig().rollout  # one update of the 4 environments in the 32 steps
    assert [r["env_steps"] for r in tuned["curve"]] == [steps] and tuned["base_file"] == out["file"]

    # flown: a closed-loop row of the stage, with the model folder's file
    rows = stage_controllers("AB", str(tmp_path / "models"))
    assert rows[PROBE.name].policy == "policy-AB-mlp3-dagger-probe"
    assert rows[PROBE_RL.name].policy == "policy-AB-mlp3-dagger-probe-rl"
    # the RL row flies as it was trained: constant-velocity prediction, no collision override
    assert (rows[PROBE_RL.name].predictor, rows[PROBE_RL.name].collision) == ("cv", "off")
    assert rows[PROBE.name].collision != "off"
    assert best_policy([r for r in rows if is_learned(r)]) == PROBE.name  # the best's order
    flown, _ = evaluate([spec], {n: rows[n].build for n in (PROBE.name, PROBE_RL.name)})
    assert [r["controller"] for r in flown] == [PROBE.name, PROBE_RL.name]

    # reported: the DAgger section names its run
    md = "\n".join(dagger_section({"policy-AB": {PROBE.key: out}}))
    assert f"| AB | {PROBE.name} | 1 |" in md
    md = "\n".join(rl_section(tmp_path, {"policy-AB": learned[("policy", "AB")]}))
    assert f"| AB | `{PROBE_RL.name}` | {steps} | 1 |" in md  # its curve: one update
    assert (tmp_path / "figures" / "rl_curves.png").stat().st_size > 0


def test_a_row_that_cannot_be_is_refused():
    with pytest.raises(ValueError, match="robust, sensed, among and dart are DAgger's"):
        Variant("x", "mlp3", robust=True)
    with pytest.raises(ValueError, match="robust, sensed, among and dart are DAgger's"):
        Variant("x", "mlp3", sensed=True)
    with pytest.raises(ValueError, match="sensed or robust, not both"):
        Variant("x", "mlp3", dagger=True, sensed=True, robust=True)
    with pytest.raises(ValueError, match="of one stage"):
        Variant("x", "mlp3", dagger=True, among=(("C", 2),))
    with pytest.raises(ValueError, match="RL or taught by DAgger, not both"):
        Variant("x", "mlp3", dagger=True, rl_of="mlp3-dagger")
