"""The path predictor that transfers: leave one scene out, the worst scene, shrunk toward cv."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nasfm.learn.modelset import load_path_predictor
from nasfm.learn.train import TrainConfig
from nasfm.people import study, transfer
from nasfm.people.paths import build_samples
from nasfm.people.predictors import CV, Predictor, constant_velocity
from nasfm.people.tracks import Recording, save_recording
from nasfm.people.transfer import (
    blend_ratio,
    blend_terms,
    choose_transfer,
    fold_terms,
    loso_splits,
    nested_check,
)
from nasfm.report.real import real_section


def _circles(seed: int, scenes: int = 4, per: int = 3, T: int = 150, noise: float = 0.002):
    """``(scene, xy)`` walks round circles (1.2 m/s, radius 3 m): a linear model beats cv."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(scenes * per):
        t = np.arange(T) / 30.0
        phase, turn = rng.uniform(0, 2 * np.pi), rng.choice([-1.0, 1.0])
        a = phase + turn * 0.4 * t  # 0.4 rad/s x 3 m = 1.2 m/s
        xy = rng.uniform(-5, 5, 2) + 3.0 * np.stack([np.cos(a), np.sin(a)], -1)
        out.append((f"sc{k % scenes}", xy + rng.normal(0, noise, xy.shape)))
    return out


def _terms(A, B, C=1.0, n=10):
    return {"A": A, "B": B, "C": C, "samples": n}


def test_blend_terms_give_the_blend_mse_exactly():
    s = build_samples(_circles(0, scenes=1, per=2))
    rng = np.random.default_rng(1)
    cv = constant_velocity().predict(s)
    pred = cv + rng.normal(0, 0.1, cv.shape)
    t = blend_terms(pred, cv, s)
    for w in (0.0, 0.3, 1.0):
        mse = np.mean((w * pred + (1 - w) * cv - s.future[:, -1]) ** 2)
        assert blend_ratio(t, w) == pytest.approx(mse / np.mean((cv - s.future[:, -1]) ** 2))
    assert blend_ratio(t, 0.0) == 1.0


def test_fold_split_never_trains_on_the_held_out_scene(monkeypatch):
    splits = loso_splits(["b", "a", "c", "d", "a"])
    assert sorted(splits) == ["a", "b", "c", "d"]
    for held, split in splits.items():
        assert split[held] == "test" and list(split.values()).count("test") == 1
        assert list(split.values()).count("val") == 1 and split[held] != "val"
    real = build_samples(_circles(2), stride=5)
    seen = []

    def fake_train(datasets, models, config):  # record what would be trained on
        seen.extend(datasets.values())
        return [Predictor("zero", lambda s: np.zeros((s.count, 2)))]

    monkeypatch.setattr(transfer, "train_predictors", fake_train)
    for held, split in loso_splits(real.scene.tolist()).items():
        seen.clear()
        out = fold_terms(real, split, TrainConfig(epochs=1), ("linear",))
        assert out["zero"]["samples"] == int(np.count_nonzero(real.scene == held))
        assert len(seen) == len(transfer.FOLD_DATASETS)
        for ds in seen:
            names = [src.name for src in ds.sources]
            trained = {names[i] for i in np.unique(ds.source[ds.split == 0])}
            assert held not in trained and trained == {s for s, q in split.items() if q == "train"}


def test_worst_scene_rule_falls_back_to_cv_where_one_scene_loses():
    # m halves cv's error on a and b, but on c any share of it adds error (B > 0)
    terms = {"a": {"m": _terms(1.0, -0.9)}, "b": {"m": _terms(1.0, -0.9)},
             "c": {"m": _terms(0.2, 0.05)}}  # fmt: skip
    mean_at_1 = np.mean([blend_ratio(terms[s]["m"], 1.0) for s in terms])
    assert mean_at_1 < 1.0  # a rule by the mean would take m
    c = choose_transfer(terms)
    assert (c.name, c.weight, c.worst) == (CV, 0.0, 1.0)
    assert all(r["ratio"] == 1.0 for r in c.per_scene.values())
    # the same loss everywhere: mse(w) = 1 - w + w², least at w = 0.5, 0.75 x cv on every scene
    same = {s: {"m": _terms(1.0, -0.5), "bad": _terms(1.0, 0.5)} for s in "abc"}
    c = choose_transfer(same)
    assert (c.name, c.weight) == ("m", 0.5) and c.worst == pytest.approx(0.75)
    assert choose_transfer(same, ready={"m": False}).name == CV  # the controller cannot load m
    assert choose_transfer(same, margin=0.7).name == CV
    nested = nested_check(terms)
    assert nested["c"]["name"] == "m" and nested["c"]["ratio"] > 1.0  # chosen without c, loses
    assert nested["a"]["name"] == CV and nested["a"]["ratio"] == 1.0


def test_chosen_predictor_loads_by_its_path_and_in_the_report(tmp_path, monkeypatch):
    people = tmp_path / "people"
    for k, (scene, xy) in enumerate(_circles(3)):
        n = xy.shape[0]
        rec = Recording(f"walk{k}", scene, f"v{k}", "csv", np.full(n, "p"),
                        np.zeros(n, np.int64), np.arange(n), xy)  # fmt: skip
        save_recording(rec, people / f"{rec.name}.parquet")
    sim = [("sim-train", xy) for _, xy in _circles(4, 1, 2)] + [
        ("sim-val", _circles(5, 1, 1)[0][1])
    ]
    monkeypatch.setattr(study, "simulated_tracks", lambda *a, **k: sim)
    calls = []

    def cache(scene, compute):
        calls.append(scene)
        return compute()

    out = tmp_path / "out"
    doc = study.run_study(people, out, val_scenes=["sc1"], test_scenes=["sc2"], epochs=2,
                          models=("linear",), fold_cache=cache)  # fmt: skip
    assert calls == ["sc0", "sc1", "sc2", "sc3"]
    chosen = json.loads((out / "chosen.json").read_text())
    assert chosen == json.loads(json.dumps(doc["chosen"]))
    assert chosen["name"] in ("linear (real)", "linear (real-1s)") and 0 < chosen["weight"] <= 1
    assert chosen["worst"] < 1.0 and chosen["test_ratio"] < 1.0
    assert max(r["ratio"] for r in doc["transfer"]["choice"]["per_scene"].values()) < 1.0
    # the controller's loader takes the file by its path and predicts the blend the study scored
    pred = load_path_predictor(out / chosen["file"])
    assert pred.model.cv_weight == chosen["weight"]
    _, xy = _circles(6, 1, 1)[0]
    got = pred.predict_track(xy, np.zeros_like(xy)) - xy
    alone = load_path_predictor(out / chosen["file"].replace("chosen/", ""))
    assert alone.model.cv_weight == 1.0  # the unblended file of the same model
    model = alone.predict_track(xy, np.zeros_like(xy)) - xy
    W, w = pred.model.window, chosen["weight"]
    cv = (xy[W:] - xy[W - 10 : -10]) * 3.0  # the velocity over the last 10 ticks, for 1 s
    np.testing.assert_allclose(got[W:], w * model[W:] + (1 - w) * cv, atol=1e-9)
    # the report shows the table of every held-out scene and names the file
    real = {
        "people": str(people),
        "envs": [],
        "summary": [],
        "predictor": chosen,
        "predictor_folds": doc["transfer"],
        "predictor_report": str(out / "predictors.md"),
    }
    md = "\n".join(real_section(real, []))
    assert "Leave one scene out, the worst scene" in md and str(out / chosen["file"]) in md
    for scene in ("sc0", "sc1", "sc2", "sc3"):
        assert f"| {scene} |" in md


def test_a_bad_blend_weight_is_one_line_naming_the_file(tmp_path):
    from nasfm.learn.datasets import Kind
    from nasfm.learn.models import ModelName, make_model, save_model
    from nasfm.people.paths import thesis_dataset

    s = build_samples(_circles(7, scenes=3, per=1), stride=5)
    ds = thesis_dataset(s, {"sc0": "train", "sc1": "val", "sc2": "test"})
    m = make_model(Kind.PREDICTOR, ModelName.NAIVE, ds)
    m.metadata["cv_blend"] = {"weight": 1.5, "window": 10}
    path = save_model(m, tmp_path / "predictor-real-naive.npz")
    with pytest.raises(ValueError, match=r"predictor-real-naive.npz: metadata cv_blend: weight"):
        load_path_predictor(path)
    m.metadata["cv_blend"] = {"weight": 0.0, "window": 10}  # all constant velocity
    pred = load_path_predictor(save_model(m, path))
    _, xy = _circles(8, 1, 1)[0]
    got = pred.predict_track(xy, np.zeros_like(xy))
    np.testing.assert_allclose(got[10:] - xy[10:], (xy[10:] - xy[:-10]) * 3.0, atol=1e-12)


def test_tracker_estimate_without_noise_is_the_recording_and_noise_costs():
    from nasfm.people.tracked import KALMAN, track_pieces, tracked_scores
    from nasfm.sim.people_detector import DetectorParams

    walks = _circles(9, scenes=2, per=2, T=200, noise=0.0)
    exact = DetectorParams(rate=30.0, sigma=0.0, sigma_rel=0.0, p_max=1.0, half_range=100.0)
    pos, vel, start = track_pieces([xy for _, xy in walks], exact)
    for (_, xy), p, t0 in zip(walks, pos, start, strict=True):
        assert t0 == 2  # confirmed on its third detector frame
        assert np.isnan(p[:t0]).all() and np.abs(p[t0:] - xy[t0:]).max() < 1e-9
    preds = [constant_velocity(), constant_velocity(30, name="cv-1s")]
    clean = tracked_scores(walks, preds, detector=exact)
    assert set(clean) == {"sc0", "sc1", "all"}
    for name in ("cv", "cv-1s"):
        assert clean["all"][name]["ratio"] == pytest.approx(1.0, abs=1e-9)
    noisy = tracked_scores(walks, preds)  # the default camera at 3 m: 0.11 m, 15 Hz, misses
    assert noisy["all"]["cv"]["ratio"] > 1.0
    assert noisy["all"]["cv"]["ratio"] > noisy["all"]["cv-1s"]["ratio"]  # a longer mean helps
    assert np.isfinite(noisy["all"][KALMAN]["tracked_mse"])
