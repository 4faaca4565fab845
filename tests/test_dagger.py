"""DAgger with the automatic expert: labelled states join the train split only."""

from __future__ import annotations

import numpy as np

from nasfm.control.expert import ExpertController
from nasfm.learn.dagger import DAggerLabeller, dagger
from nasfm.learn.datasets import build_policy_dataset
from nasfm.learn.train import train_all
from nasfm.perception.features import ConstantVelocityPredictor
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate
from nasfm.world.splits import split_indices


def test_dagger_aggregates_expert_labels_into_the_train_split():
    envs = [("K", i) for i in split_indices("K", "train", 2)]
    envs += [("K", split_indices("K", "val", 1)[0]), ("K", split_indices("K", "test", 1)[0])]
    specs = [generate(t, i, 0) for t, i in envs]
    base = build_policy_dataset("KL", rollout(specs, ExpertController()))

    def train(data):
        return train_all("policy", data, models=["linear"]).models["linear"]

    policy, data, history = dagger(
        base, specs[:2], train, ConstantVelocityPredictor, iterations=1, log=lambda m: None
    )
    before, after = base.counts(), data.counts()
    assert after["val"] == before["val"] and after["test"] == before["test"]
    added = after["train"] - before["train"]
    assert added == history[0]["labelled"] > 0
    # the old samples are untouched and the standardisation comes from the train split
    assert np.array_equal(data.X[: base.samples], base.X)
    train_x = data.X[data.split == 0]
    np.testing.assert_allclose(data.standardisation.x(train_x).mean(axis=0), 0.0, atol=1e-9)
    assert len(data.sources) == len(base.sources) + 2
    assert all(s.split == "train" for s in data.sources[len(base.sources) :])
    assert policy.layout == base.layout


def test_labeller_flies_the_mixture_and_records_the_expert():
    spec = generate("K", 0, 0)
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=60))
    policy = train_all("policy", base, models=["naive"]).models["naive"]  # predicts zero
    from nasfm.control.nasfm import NASFMController

    lab = DAggerLabeller(NASFMController(policy), ExpertController(), beta=0.5)
    (ep,) = rollout([spec], lab, max_steps=30)
    labels = np.concatenate(lab.Y)
    # the naive learner commands 0, so the drone flew half the expert's command
    assert labels.shape == (30, 3)
    np.testing.assert_allclose(ep.drone_acc[:30], 0.5 * labels, atol=1e-12)
