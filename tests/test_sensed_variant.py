"""The variant taught on what the drone senses (``mlp3-dagger-sensed``): its learner flies and
sees the world sensed on board while the privileged expert labels from the truth, through the
pipeline's DAgger stage; the study flies it only where the world is sensed, and ideal."""

from __future__ import annotations

import numpy as np

import nasfm.pipeline.learning as learning
import nasfm.pipeline.robustness as study
from nasfm.control.expert import ExpertController
from nasfm.control.nasfm import NASFMController
from nasfm.control.sensed import SensedView, truth_flown
from nasfm.learn import dagger as dagger_module
from nasfm.learn.dagger import DAggerLabeller
from nasfm.learn.datasets import build_policy_dataset, save_dataset
from nasfm.learn.train import train_all
from nasfm.perception.predictor import ConstantVelocityPredictor
from nasfm.pipeline.learning import SENSED_CONDITIONS, Place, dagger_stage
from nasfm.pipeline.runner import Runner
from nasfm.pipeline.settings import ReproduceSettings
from nasfm.report.tables import dagger_section
from nasfm.sim.conditions import IDEAL, STUDY_PRESETS, parse_conditions
from nasfm.sim.rollout import rollout
from nasfm.stages import VARIANTS, sensed_variants
from nasfm.world.generate import generate
from nasfm.world.geometry import BOX, CYLINDER
from nasfm.world.spec import EnvSpec
from nasfm.world.splits import split_indices

SENSED = VARIANTS["mlp3-dagger-sensed"]
EXACT_SEEN = parse_conditions(sensing="exact+seen")


def _trunk_ahead() -> EnvSpec:
    """The drone at x = 0 with a trunk 2 m ahead of it, in its range sensor's view."""
    return EnvSpec.model_validate(
        {"drone": {"position": [0.0, -0.9, 2.2]},
         "companion": {"position": [0.0, 0.0], "goals": [[9.0, 0.0]], "speed": 0.8},
         "time_limit": 3.0, "trunks": [{"center": [2.0, -0.8], "radius": 0.3, "height": 4.0}]}
    )  # fmt: skip


class ShownSolids(ConstantVelocityPredictor):
    """Constant velocity that keeps the kinds of the solids of every world it is shown."""

    def __init__(self) -> None:
        super().__init__()
        self.kinds: list[np.ndarray] = []
        self.counts: list[int] = []

    def predict(self, world):
        s = world.solids
        self.kinds.append(s.kind[0, : s.count[0]].copy())
        self.counts.append(int(s.count[0]))
        return super().predict(world)


def _labelled(policy, view, conditions, steps=40):
    """(features, labels, shown solids) of a hovering learner (beta 0: the learner flies)."""
    shown = ShownSolids()
    lab = DAggerLabeller(NASFMController(policy, shown), ExpertController(), 0.0, view=view)
    rollout([_trunk_ahead()], lab, conditions=conditions, max_steps=steps)
    return np.concatenate(lab.X), np.concatenate(lab.Y), shown


def test_the_learner_sees_what_the_drone_senses_while_the_expert_labels_the_truth():
    demos = rollout([generate("K", 0, 0)], ExpertController(), max_steps=20)
    naive = train_all("policy", build_policy_dataset("KL", demos), models=["naive"])
    policy = naive.models["naive"]  # commands zero: every run flies the same hover
    assert truth_flown(EXACT_SEEN) == IDEAL  # the labeller is shown the truth
    x, y, shown = _labelled(policy, SensedView(EXACT_SEEN), truth_flown(EXACT_SEEN))
    # the learner was shown the range sensor's memory (boxes), never the trunk of the map
    assert all((k == BOX).all() for k in shown.kinds) and max(shown.counts) > 0
    # ... the very world a rollout under the sensed conditions shows a controller
    x_seen, y_seen, _ = _labelled(policy, None, EXACT_SEEN)
    np.testing.assert_array_equal(x, x_seen)
    # the labels are the privileged expert's on the truth, as flown on the map
    x_map, y_map, on_map = _labelled(policy, None, IDEAL)
    assert all((k == CYLINDER).any() for k in on_map.kinds)
    np.testing.assert_array_equal(y, y_map)
    assert np.abs(x - x_map).max() > 0.1  # the sensed features are not the map's
    assert np.abs(y - y_seen).max() > 0.1  # nor the labels those of an expert on the memory


def test_the_dagger_stage_teaches_the_sensed_variant_on_the_sensed_conditions(
    tmp_path, monkeypatch
):
    real = learning.generate

    def short(*args, **kwargs):  # the DAgger flights cut to 2 s, so the test stays fast
        return real(*args, **kwargs).model_copy(update={"time_limit": 2.0})

    views: list[tuple[bool, bool]] = []  # per frame: a trunk in the truth, in the learner's

    def trunk(world) -> bool:
        s = world.solids
        return bool((s.kind[0, : s.count[0]] == CYLINDER).any())

    class SpiedView(SensedView):
        def __call__(self, world):
            seen = super().__call__(world)
            views.append((trunk(world), trunk(seen)))
            return seen

    monkeypatch.setattr(learning, "generate", short)
    monkeypatch.setattr(dagger_module, "SensedView", SpiedView)
    (train,) = split_indices("K", "train", 1)
    (val,) = split_indices("K", "val", 1)
    demos = rollout([generate("K", train, 0), generate("K", val, 0)], ExpertController(),
                    max_steps=40)  # fmt: skip
    save_dataset(build_policy_dataset("KL", demos), tmp_path / "datasets" / "policy-KL.npz")
    (tmp_path / "models").mkdir()
    settings = ReproduceSettings(quick=True, dagger=2, epochs=2, out=tmp_path, robust=True)
    assert SENSED in settings.dagger_variants("KL")  # with the robust variants (quick: off)
    assert SENSED not in ReproduceSettings(quick=True).dagger_variants("KL")
    place = Place(settings, tmp_path / "cache", tmp_path / "models", lambda _: None)
    out = dagger_stage(place, "KL", None, {"sensed": 1}, SENSED)
    assert out["file"].endswith("policy-KL-mlp3-dagger-sensed.npz")
    # its iterations flew the sensed conditions in turn; its learner was shown the memory
    assert [h["conditions"] for h in out["history"]] == [c.label for c in SENSED_CONDITIONS[:2]]
    assert views and all(truth and not seen for truth, seen in views)
    assert out["history"][0]["labelled"] > 0
    md = "\n".join(dagger_section({"policy-KL": {SENSED.key: out}}))  # the report names it
    assert f"| KL | {SENSED.name} | 2 | {SENSED_CONDITIONS[1].label} |" in md


def test_a_sensed_row_flies_only_where_the_world_is_sensed_and_in_the_ideal_simulator(
    tmp_path, monkeypatch
):
    models = tmp_path / "models"
    models.mkdir()
    for name in ("mlp3", *sensed_variants()):  # (the study lists files; it flies none here)
        (models / f"policy-KL-{name}.npz").touch()
    rows = study.study_controllers("KL", models, quick=True)
    sensed = [SENSED.name, SENSED.name + " + safety filter", study.SENSED_EXPERT]
    assert set(sensed) <= set(rows)
    assert not set(sensed) & set(study.study_controllers("KL", models, True, sensed=False))
    calls = []
    monkeypatch.setattr(study, "_flown", lambda groups, name, build, label, tests:
                        calls.append((label, name)) or [[] for _ in tests])  # fmt: skip
    study.robustness_rows(0, models, 1, True, {}, Runner(tmp_path / "cache", 1, lambda _: 0))
    where = {row: {label for label, name in calls if name == row} for row in sensed + ["mlp3"]}
    expected = {"ideal", "quadrotor+mocap+gusts+seen", "ardrone+onboard+seen"}
    assert {label for label, c in STUDY_PRESETS.items() if study.flies_sensed(c)} == expected
    assert all(where[row] == expected for row in sensed)
    assert where["mlp3"] == set(STUDY_PRESETS)  # the others fly under every condition
