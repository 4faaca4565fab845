"""The per-process read cache of model files: one read per file, a changed file read again."""

from __future__ import annotations

import os

import numpy as np
import pytest

import deploy_models
from nasfm.learn.models import save_model
from nasfm.learn.modelset import ModelSet, clear_read_cache, read_model
from nasfm.learn.train import TrainConfig, fit


@pytest.fixture(scope="module")
def models():
    data = deploy_models.datasets(n=240, seed=1)
    config = TrainConfig(epochs=1, lr=5e-3, batch_size=64)
    policies = [fit("policy", "mlp3", data["policy"], config.model_copy(update={"seed": s}))
                for s in (0, 1)]  # fmt: skip
    return policies + [
        fit("predictor", "mlp3", data["predictor"], config),
        fit("collision", "mlp2", data["collision"], config),
    ]


def test_same_file_read_once_and_again_after_it_changes(tmp_path, models):
    clear_read_cache()
    path = save_model(models[0], tmp_path)
    first = read_model(path, "policy")
    assert read_model(path, "policy") is first
    assert read_model(str(path), "policy", stage="KL") is not first  # other checks asked
    x = np.random.default_rng(0).normal(size=(3, len(first.feature_names)))
    before = first.predict(x)
    save_model(models[1], path)  # the file written again (another model)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # whatever the clock's grain
    second = read_model(path, "policy")
    assert second is not first
    assert not np.array_equal(second.predict(x), before)
    clear_read_cache()
    assert np.array_equal(read_model(path, "policy").predict(x), second.predict(x))


def test_refused_file_is_refused_every_time_and_torch_models_are_fresh(tmp_path, models):
    clear_read_cache()
    path = save_model(models[0], tmp_path)
    for _ in range(2):
        with pytest.raises(ValueError, match="collision"):
            read_model(path, "collision")
    assert read_model(path, "policy", numpy=False) is not read_model(path, "policy", numpy=False)


def test_model_set_loads_share_the_models(tmp_path, models):
    clear_read_cache()
    for model in (models[0], *models[2:]):
        save_model(model, tmp_path)
    a, b = ModelSet.load(tmp_path), ModelSet.load(tmp_path)
    assert (a.policy, a.predictor, a.detector) == (b.policy, b.predictor, b.detector)
    assert a.policy is b.policy and a.predictor is b.predictor and a.detector is b.detector
