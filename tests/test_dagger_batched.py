"""DAgger flown as one batch: the labels of today's code, the episodes of one batch at a time.

``tests/data/dagger_round.npz`` holds a small labelling round (three environments of 2-3 s,
a fixed linear learner, the expert mixed in at one half, command noise) flown by the code at
commit 81e36c3, before the labeller and the expert were batched and fused: the features, the
expert's labels and the drone's path of every frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nasfm.control.expert import ExpertController
from nasfm.control.nasfm import NASFMController
from nasfm.learn.dagger import DAggerLabeller, dagger
from nasfm.learn.datasets import build_policy_dataset
from nasfm.learn.train import train_all
from nasfm.perception.predictor import ConstantVelocityPredictor
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate

ROUND = Path(__file__).parent / "data" / "dagger_round.npz"


class _Linear:
    """A fixed linear policy on the full layout (its command depends on every feature)."""

    layout = "full"
    stem = "test-linear"

    def __init__(self) -> None:
        self.W = np.random.default_rng(5).normal(0.0, 0.3, (15, 3))

    def predict(self, x: np.ndarray) -> np.ndarray:
        return x @ self.W


def _specs() -> list:
    """K, L (people) and C (trees) environments cut to 2, 3 and 2.5 s: ragged ends."""
    picks = [(("K", 0), 2.0), (("L", 3), 3.0), (("C", 1), 2.5)]
    return [generate(t, i, 0).model_copy(update={"time_limit": s}) for (t, i), s in picks]


def test_labels_and_flights_equal_todays_on_a_small_round():
    lab = DAggerLabeller(NASFMController(_Linear()), ExpertController(), 0.5, 0.3, (0, 1, 0))
    episodes = rollout(_specs(), lab, batch_size=3)
    ref = np.load(ROUND)
    assert [e.frames for e in episodes] == [61, 91, 76]
    np.testing.assert_array_equal(np.concatenate(lab.env), ref["env"])
    np.testing.assert_allclose(np.concatenate(lab.Y), ref["Y"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.concatenate(lab.X), ref["X"], rtol=0, atol=1e-9)
    for b, ep in enumerate(episodes):
        np.testing.assert_allclose(ep.drone_pos, ref[f"drone_pos{b}"], rtol=0, atol=1e-9)


def test_one_batch_flies_what_one_batch_at_a_time_flies():
    """All batches in one rollout (padding: the crowds differ) equal one rollout per batch,
    frame for frame, with each batch's command noise from its own stream."""
    specs = _specs()
    base = build_policy_dataset("KL", rollout(specs[:1], ExpertController(), max_steps=30))
    policy = train_all("policy", base, models=["linear"], epochs=2).models["linear"]

    def run(together: bool):
        return dagger(base, specs, lambda d, p: policy, ConstantVelocityPredictor, 1,
                      noise=0.3, seed=4, start=policy, batch=2, together=together,
                      log=lambda m: None)  # fmt: skip

    _, alone, history = run(False)
    _, joined, again = run(True)
    np.testing.assert_array_equal(joined.X, alone.X)
    np.testing.assert_array_equal(joined.Y, alone.Y)
    assert joined.sources == alone.sources
    assert [s.frames for s in joined.sources[len(base.sources) :]] == [61, 91, 76]
    assert again == history
    assert history[0]["labelled"] == 61 + 91 + 76 - 3  # every frame but each last one


def test_groups_draw_each_batchs_noise_stream():
    """A labeller of two groups draws each group's rows as that group alone would."""
    learner = NASFMController(_Linear())
    both = DAggerLabeller(learner, ExpertController(), 1.0, 0.5, groups=[((1,), 2), ((2,), 1)])
    kicks = [both._kick((3, 3)) for _ in range(2)]
    first, second = np.random.default_rng((1,)), np.random.default_rng((2,))
    for k in kicks:
        np.testing.assert_array_equal(k[:2], first.normal(0.0, 0.5, (2, 3)))
        np.testing.assert_array_equal(k[2:], second.normal(0.0, 0.5, (1, 3)))
