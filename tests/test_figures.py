"""Learning figures (thesis Figs 5.2, 5.5, 5.6, 6.x), ``nasfm tables learning``, bench CLI."""

from __future__ import annotations

import json
import logging

import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control import make_controller
from nasfm.episodes.store import save_episode
from nasfm.learn.datasets import (
    build_collision_dataset,
    build_path_dataset,
    build_policy_dataset,
    save_dataset,
)
from nasfm.learn.models import model_filename, save_model
from nasfm.learn.train import train_all
from nasfm.report.figures import learning_figures
from nasfm.sim.rollout import rollout
from nasfm.world.generate import env_name, generate
from nasfm.world.splits import split_indices

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Environment indices: one per split (train / val / test, SPEC §3), more for Collision.
AB_EXPERT = [("A", 0), ("A", 62), ("A", 70), ("B", 71)]
KL_EXPERT = [("K", 0), ("K", 70), ("K", 85)]
PATHS = [("Paths", i) for i in (0, 40, 50)]
COLLISION = [("Collision", i) for i in (0, 1, 2, 3, 400, 500, 501, 502, 503, 504)]


def _part(env_type: str, index: int) -> str:
    return next(p for p in ("train", "val", "test") if index in split_indices(env_type, p))


def _record(demos, pairs, controller, max_steps=None):
    """Fly and save the episodes as ``nasfm reproduce`` lays them out."""
    episodes = rollout([generate(t, i, 0) for t, i in pairs], make_controller(controller),
                       max_steps=max_steps)  # fmt: skip
    for (t, i), ep in zip(pairs, episodes, strict=True):
        save_episode(ep, demos / t / _part(t, i) / f"{env_name(t, i)}.parquet")
    return episodes


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny ``OUT`` folder: demos, cache/datasets and models (2 epochs) of 4 stages."""
    out = tmp_path_factory.mktemp("out")
    demos, ds_dir, models = out / "demos", out / "cache" / "datasets", out / "models"
    datasets = {
        ("policy", "AB"): build_policy_dataset("AB", _record(demos, AB_EXPERT, "expert", 120)),
        ("policy", "KL"): build_policy_dataset("KL", _record(demos, KL_EXPERT, "expert", 120)),
        ("predictor", "paths"): build_path_dataset(_record(demos, PATHS, "follow")),
        ("collision", "collision"): build_collision_dataset(_record(demos, COLLISION, "straight")),
    }
    for (kind, stage), ds in datasets.items():
        save_dataset(ds, ds_dir / f"{kind}-{stage}.npz")
        for name, model in train_all(kind, ds, epochs=2).models.items():
            save_model(model, models / model_filename(kind, stage, name))
    return out


def _check_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > 10_000, (path, len(data))


def test_learning_figures_write_pngs_with_thesis_captions(run, tmp_path):
    figs = learning_figures(tmp_path, run / "models", run / "cache" / "datasets", run / "demos")
    captions = [c for c, _ in figs]
    numbers = [c.split(" (thesis)")[0] for c in captions]
    # Thesis order; no D or Lab data, so no Figs 6.5 / 6.9.
    assert numbers == ["Figure 5.2", "Figure 5.5", "Figure 5.6", "Figure 6.4", "Figure 6.8"]
    for _, png in figs:
        assert png.parent == tmp_path
        _check_png(png)
    by = dict(zip(numbers, captions, strict=True))
    assert "naive, linear, mlp3, mlp5" in by["Figure 5.2"]
    assert "a_x" in by["Figure 6.4"] and "type A" in by["Figure 6.4"]
    assert "a_z" in by["Figure 6.8"]  # the thesis's y (up) is our z
    assert "logistic, mlp2, mlp3" in by["Figure 5.5"] and "naive" not in by["Figure 5.5"]
    assert "d_C, d_B and d_A" in by["Figure 5.6"]
    assert "A 3" in by["Figure 5.6"] and "K 3" in by["Figure 5.6"]  # expert demos only
    assert "Paths" not in by["Figure 5.6"] and "Collision" not in by["Figure 5.6"]
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave nothing behind


def test_learning_figures_skip_what_is_missing_or_broken(run, tmp_path, caplog):
    assert learning_figures(tmp_path, tmp_path / "x", tmp_path / "y", tmp_path / "z") == []
    assert learning_figures(tmp_path, None, None, None) == []
    # A corrupt dataset and a corrupt model: those figures go, the others stay.
    ds_dir = tmp_path / "datasets"
    ds_dir.mkdir()
    for f in (run / "cache" / "datasets").iterdir():
        (ds_dir / f.name).write_bytes(f.read_bytes())
    (ds_dir / "policy-AB.npz").write_bytes(b"not a zip")
    models = tmp_path / "models"
    models.mkdir()
    for f in (run / "models").iterdir():
        (models / f.name).write_bytes(f.read_bytes())
    for f in models.glob("collision-*"):
        f.write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING, logger="nasfm.report.figures"):
        figs = learning_figures(tmp_path / "figs", models, ds_dir, None)
    numbers = [c.split(" (thesis)")[0] for c, _ in figs]
    assert numbers == ["Figure 5.2", "Figure 6.8"]
    assert "policy-AB.npz" in caplog.text and "collision-collision-mlp2.npz" in caplog.text


def test_tables_learning_prints_ours_beside_the_thesis(run, tmp_path):
    res = CliRunner().invoke(app, ["tables", "learning", "--models", str(run / "models")])
    assert res.exit_code == 0, res.output
    out = res.stdout
    for heading in ("## Table 5.1", "## Table 5.2", "## Table 6.1", "## Table 6.3"):
        assert heading in out
    assert "Table 6.2" not in out and "Table 6.4" not in out  # no D / Lab models
    assert "test skill (thesis)" in out and "acc % (thesis)" in out
    assert "86.891" in out  # Table 5.2, naive test accuracy of the thesis
    assert "0.458" in out  # Table 6.1, naive train MSE of the thesis (×1e-3)
    assert "Figure" not in out  # no --out, no figures


def test_tables_learning_writes_figures_with_out(run, tmp_path):
    res = CliRunner().invoke(
        app, ["tables", "learning", "--models", str(run / "models"), "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    assert res.stdout.count("![Figure") == 5  # datasets and demos found beside the models
    for png in tmp_path.glob("*.png"):
        _check_png(png)
    assert len(list(tmp_path.glob("*.png"))) == 5


def test_tables_learning_refuses_missing_or_empty_folder(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["tables", "learning", "--models", str(tmp_path / "none")])
    assert res.exit_code == 1
    assert res.stderr.strip() == f"error: {tmp_path / 'none'}: no such model folder"
    res = runner.invoke(app, ["tables", "learning", "--models", str(tmp_path)])
    assert res.exit_code == 1 and len(res.stderr.strip().splitlines()) == 1
    assert "no trained model files" in res.stderr


@pytest.mark.parametrize("with_models", [False, True])
def test_bench_models_json(run, with_models):
    args = ["bench", "models", "--json", "--calls", "20", "--batch", "512"]
    if with_models:
        args += ["--models", str(run / "models")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    for key in ("controller_step_us", "controller_step_us_torch", "batched_samples_per_s",
                "batched_samples_per_s_numpy", "batched_samples_per_s_model_predict"):  # fmt: skip
        assert isinstance(r[key], float) and r[key] > 0, key
    for part in ("predictor", "features", "policy", "collision"):
        assert r["single_step"]["numpy"]["components_us"][part] > 0
    expected = "policy-KL-mlp5" if with_models else "policy-KL-mlp5"
    assert r["models"]["policy"] == expected
    assert r["models"]["source"] == (str(run / "models") if with_models else
                                     "untrained (in-process)")  # fmt: skip


def test_bench_models_refuses_missing_folder(tmp_path):
    res = CliRunner().invoke(app, ["bench", "models", "--models", str(tmp_path / "none")])
    assert res.exit_code == 1
    assert res.stderr.strip() == f"error: {tmp_path / 'none'}: no such model folder"
