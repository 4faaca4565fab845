"""DAgger with the automatic expert: labelled states join the train split only."""

from __future__ import annotations

import numpy as np

from nasfm.control.expert import ExpertController
from nasfm.learn.dagger import DAggerLabeller, dagger
from nasfm.learn.datasets import build_policy_dataset
from nasfm.learn.train import train_all
from nasfm.perception.predictor import ConstantVelocityPredictor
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


def _labelled(spec, beta, noise, seed=0, steps=90):
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=60))
    policy = train_all("policy", base, models=["naive"]).models["naive"]  # predicts zero
    from nasfm.control.nasfm import NASFMController

    lab = DAggerLabeller(NASFMController(policy), ExpertController(), beta, noise, seed)
    (ep,) = rollout([spec], lab, max_steps=steps)
    return lab, ep


def test_noise_injection_flies_the_noisy_command_and_records_the_clean_label():
    """DART (beta = 1, noise): the drone flies expert + noise; the label is the expert's."""
    spec = generate("K", 0, 0)
    lab, ep = _labelled(spec, beta=1.0, noise=0.5, seed=3)
    labels, kicks = np.concatenate(lab.Y), np.concatenate(lab.kicks)
    assert labels.shape == kicks.shape == (90, 3)
    flown = labels + kicks
    free = np.all(np.abs(flown) < 3.0, axis=1)  # inside the drone's 3 m/s² limit: not clipped
    assert free.sum() > 60
    np.testing.assert_allclose(ep.drone_acc[:90][free], flown[free], atol=1e-12)
    assert 0.4 < kicks.std() < 0.6
    # the same seed flies the same episode; another seed another one
    again, ep2 = _labelled(spec, beta=1.0, noise=0.5, seed=3)
    np.testing.assert_array_equal(ep2.drone_pos, ep.drone_pos)
    _, ep3 = _labelled(spec, beta=1.0, noise=0.5, seed=4)
    assert np.abs(ep3.drone_pos - ep.drone_pos).max() > 1e-3
    # the label is the expert's command in the state flown (its own, clean, choice)
    clean, _ = _labelled(spec, beta=1.0, noise=0.0)
    np.testing.assert_allclose(np.concatenate(clean.Y)[0], labels[0], atol=1e-12)


def test_a_negative_noise_is_refused():
    import pytest

    from nasfm.control.nasfm import NASFMController

    spec = generate("K", 0, 0)
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=30))
    policy = train_all("policy", base, models=["naive"]).models["naive"]
    with pytest.raises(ValueError, match="noise: -1.0 m/s² is not a standard deviation"):
        DAggerLabeller(NASFMController(policy), ExpertController(), 1.0, noise=-1.0)
