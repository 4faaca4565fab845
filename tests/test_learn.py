"""Learning: datasets (SPEC §5-§7, §9), models, the training loop, predictor and detector, CLI."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control import make_controller
from nasfm.episodes.store import save_episode
from nasfm.learn.datasets import (
    PARTS,
    Dataset,
    DatasetError,
    Standardisation,
    build_collision_dataset,
    build_path_dataset,
    build_policy_dataset,
    load_dataset,
    save_dataset,
    visited_collision_samples,
    with_visited_states,
)
from nasfm.learn.models import (
    LayoutMismatchError,
    ModelFileError,
    check_layout,
    load_model,
    make_model,
    save_model,
)
from nasfm.learn.modelset import load_collision_detector, load_path_predictor
from nasfm.learn.train import TrainConfig, fit, train_all
from nasfm.perception.features import LAYOUTS, episode_world
from nasfm.perception.predictor import LearnedPathPredictor, PathModel
from nasfm.sim.episode import Episode
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Outcome, concat, take
from nasfm.world.generate import env_name, generate
from nasfm.world.spec import parse_env
from nasfm.world.splits import split_indices

# Environment indices per split (SPEC §3): K train 0-69, val 70-84, test 85-99; L train 0-89,
# val 90-109, test 110-129; Paths train 0-39, val 40-49, test 50-59; Collision 0-399 / -499 / -599.
KL_EXPERT = [("K", i) for i in (0, 1, 2, 70, 85)] + [("L", i) for i in (0, 90, 110)]
PATHS = [0, 1, 2, 3, 4, 5, 40, 41, 50, 51]
COLLISION = [*range(24), *range(400, 408), *range(500, 508)]


def _episodes(pairs, controller, max_steps=None):
    specs = [generate(t, i, 0) for t, i in pairs]
    return rollout(specs, make_controller(controller), max_steps=max_steps)


@pytest.fixture(scope="session")
def data(tmp_path_factory):
    """Small episode sets: K/L by the expert (short), Paths, Collision; also on disk."""
    root = tmp_path_factory.mktemp("episodes")
    kl = _episodes(KL_EXPERT, "expert", max_steps=90)
    paths = _episodes([("Paths", i) for i in PATHS], "straight")
    collision = _episodes([("Collision", i) for i in COLLISION], "straight")
    for ep in (*kl, *paths, *collision):
        save_episode(ep, root / f"{env_name(ep.env.env_type, ep.env.meta.index)}.parquet")
    ab = _episodes([("A", 0), ("B", 70), ("A", 75)], "follow", max_steps=40)
    for ep in ab:
        save_episode(ep, root / f"{env_name(ep.env.env_type, ep.env.meta.index)}.parquet")
    return {"dir": root, "kl": kl, "paths": paths, "collision": collision, "ab": ab}


@pytest.fixture(scope="session")
def datasets(data):
    return {
        "kl": build_policy_dataset("KL", data["kl"]),
        "ab": build_policy_dataset("AB", data["ab"]),
        "paths": build_path_dataset(data["paths"]),
        "collision": build_collision_dataset(data["collision"]),
    }


def _toy_dataset(kind: str, layout: str, F: int, O: int, n: int = 64) -> Dataset:
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(n, F)), rng.normal(size=(n, O))
    if kind == "collision":
        Y = (Y > 1.0).astype(np.float64)
    split = np.repeat(np.arange(3, dtype=np.int8), [n - 2 * (n // 4), n // 4, n // 4])
    names = LAYOUTS.get(layout, tuple(f"f{i}" for i in range(F)))
    stage = {"policy": "KL" if F == 15 else "AB", "predictor": "paths"}.get(kind, "collision")
    return Dataset(kind, stage, layout, tuple(names), tuple(f"y{i}" for i in range(O)), X, Y,
                   split, np.zeros(n, dtype=np.int32), Standardisation.fit(X, Y), ())  # fmt: skip


# ----------------------------------------------------------------------------- models


@pytest.mark.parametrize(
    ("kind", "layout", "F", "O", "counts"),
    [
        ("policy", "vertical", 13, 3, {"linear": 42, "mlp3": 761, "mlp5": 1493, "mlp3-wide": 5251}),
        ("policy", "full", 15, 3, {"linear": 48, "mlp3": 797, "mlp5": 1529, "mlp3-wide": 5379}),
        ("predictor", "increments", 10, 1, {"linear": 11, "mlp3": 591, "mlp5": 1339}),
        ("collision", "collision", 6, 1, {"logistic": 7, "mlp2": 241, "mlp3": 691}),
    ],
)
def test_parameter_counts_match_the_thesis_and_the_wide_policys_widths(kind, layout, F, O, counts):
    ds = _toy_dataset(kind, layout, F, O)
    for name, count in counts.items():
        model = make_model(kind, name, ds)
        assert model.parameter_count() == count, name
        if model.module is not None:
            assert count == sum(p.numel() for p in model.module.parameters() if p.requires_grad)
    # the linear policy: 14 / 16 parameters per output (SPEC §9)
    if kind == "policy":
        assert counts["linear"] // O == F + 1
    assert make_model(kind, "naive", ds).parameter_count() == 0


def test_mlp_activations_and_dropouts():
    ds = _toy_dataset("policy", "vertical", 13, 3)
    mods = [type(m).__name__ for m in make_model("policy", "mlp5", ds).module.net]
    assert mods == ["Linear", "Tanh", "Dropout"] * 4 + ["Linear"]
    drops = [m.p for m in make_model("policy", "mlp5", ds).module.net if hasattr(m, "p")]
    assert drops == [0.15, 0.1, 0.75, 0.5]
    wide = [type(m).__name__ for m in make_model("policy", "mlp3-wide", ds).module.net]
    assert wide == ["Linear", "Tanh"] * 2 + ["Linear"]  # beyond the thesis: no dropout
    collision = make_model("collision", "mlp3", _toy_dataset("collision", "collision", 6, 1))
    assert [type(m).__name__ for m in collision.module.net] == ["Linear", "ReLU"] * 2 + ["Linear"]


# ----------------------------------------------------------------------------- datasets


def test_policy_datasets_have_the_stage_layout(datasets, data):
    kl, ab = datasets["kl"], datasets["ab"]
    assert kl.X.shape[1] == 15 and kl.layout == "full"
    assert kl.feature_names == LAYOUTS["full"]
    assert ab.X.shape[1] == 13 and ab.layout == "vertical"
    assert kl.target_names == ("a_x", "a_y", "a_z")
    # frames 0 .. T-2 of each episode, the target is the recorded command
    assert kl.samples == sum(ep.frames - 1 for ep in data["kl"])
    first = data["kl"][0]
    np.testing.assert_array_equal(kl.Y[kl.source == 0], first.drone_acc[:-1])
    assert kl.predictor["name"] == "constant-velocity"
    assert all(len(s.sha256) == 64 for s in kl.sources)


def test_splits_are_by_whole_trajectory(datasets):
    for ds in datasets.values():
        for k, src in enumerate(ds.sources):
            codes = np.unique(ds.split[ds.source == k])
            assert codes.size <= 1, src.name  # one episode, one split
            if codes.size:
                assert PARTS[codes[0]] == src.split
            assert src.index in split_indices(src.env_type, src.split)
    kl = datasets["kl"]
    assert {s.split for s in kl.sources} == set(PARTS)
    assert all(v > 0 for v in kl.counts().values())


def test_standardisation_uses_the_train_split_only(datasets):
    kl = datasets["kl"]
    X, Y = kl.part("train")
    np.testing.assert_allclose(kl.standardisation.x_mean, X.mean(axis=0))
    np.testing.assert_allclose(kl.standardisation.y_std, Y.std(axis=0))
    assert not np.allclose(kl.standardisation.x_mean, kl.X.mean(axis=0))
    col = datasets["collision"]
    assert np.all(col.standardisation.y_mean == 0) and np.all(col.standardisation.y_std == 1)


def _hand_episode(x: np.ndarray, y: np.ndarray, env_type: str, index: int) -> Episode:
    T = x.size
    spec = parse_env({"meta": {"type": env_type, "index": index},
                      "drone": {"position": [0.0, 0.0, 2.0]},
                      "companion": {"position": [0, 0], "goals": [[5, 0]]}})  # fmt: skip
    people = np.stack([x, y], axis=1)[:, None, :]
    z3 = np.zeros((T, 3))
    drone = z3 + [0.0, 0.0, 2.0]
    return Episode(spec, "test", Outcome.REACHED, drone, z3, z3, people, np.zeros_like(people),
                   np.zeros(T, dtype=np.int8))  # fmt: skip


def test_path_windows_never_cross_trajectories():
    t = np.arange(60.0)
    a = _hand_episode(0.01 * t**2, -t, "Paths", 0)  # increments 0.01 (2k+1), -1
    b = _hand_episode(1000 + 5 * t, 3 * t, "Paths", 40)
    ds = build_path_dataset([a, b])
    n = 60 - 10 - 30
    assert ds.samples == 2 * 2 * n and ds.X.shape[1] == 10
    for k, ep in enumerate((a, b)):
        X, Y = ds.X[ds.source == k], ds.Y[ds.source == k, 0]
        for axis in range(2):
            pos = ep.companion_pos[:, axis]
            for j in range(n):
                tt = 10 + j
                np.testing.assert_allclose(X[axis * n + j], np.diff(pos[tt - 10 : tt + 1]))
                assert Y[axis * n + j] == pytest.approx(pos[tt + 30] - pos[tt])
    # b's increments are 5 and 3 exactly; a window mixing a and b would hold a jump of ~1000
    assert np.abs(ds.X).max() < 10
    assert {s.split for s in ds.sources} == {"train", "val"}


def test_collision_labels_are_the_last_30_frames(datasets, data):
    ds = datasets["collision"]
    for k, ep in enumerate(data["collision"]):
        y = ds.Y[ds.source == k, 0]
        assert y.size == ep.frames
        if ep.outcome == Outcome.COLLISION:
            assert np.all(y[-30:] == 1) and np.all(y[:-30] == 0)
    assert sum(ep.outcome == Outcome.COLLISION for ep in data["collision"]) >= 30
    np.testing.assert_array_equal(ds.X[ds.source == 0, 3:], data["collision"][0].drone_vel)
    t = np.arange(40.0)
    timeout = dataclasses.replace(_hand_episode(t, t, "Collision", 0), outcome=Outcome.TIMEOUT)
    assert build_collision_dataset([timeout]).Y.sum() == 0


def test_visited_states_are_positive_in_the_second_before_an_obstacle_contact(datasets):
    """A policy flies on after a contact: frames within 30 before (and at) an obstacle, floor
    or bounds contact are 1, a person contact makes none; every 3rd frame else is kept."""
    T = 200
    ep = _hand_episode(np.zeros(T), np.zeros(T), "A", 3)
    contact = np.zeros(T, dtype=np.int8)
    contact[100] = 1  # an obstacle
    contact[150:153] = 4  # a person: not the detector's
    contact[199] = 8  # the bounds, in the last frame
    ep = dataclasses.replace(ep, contact=contact)
    X, Y = visited_collision_samples(ep)
    t = np.arange(T)
    positive = ((t >= 71) & (t <= 100)) | (t >= 170)
    kept = positive | (t % 3 == 0)
    np.testing.assert_array_equal(Y[:, 0], positive[kept].astype(float))
    assert X.shape == (kept.sum(), 6)
    base = datasets["collision"]
    both = with_visited_states(base, iter([ep, ep]))  # a generator is enough
    n = len(base.X)
    assert both.samples == n + 2 * kept.sum() and both.info["visited"]["episodes"] == 2
    assert both.info["visited"]["positives"] == 2 * positive.sum()
    assert np.all(both.split[n:] == 0) and both.counts()["val"] == base.counts()["val"]
    np.testing.assert_array_equal(both.X[:n], base.X)
    assert both.sources[-1].name == f"visited-{ep.env.meta.name}" and both.source[-1] == len(
        base.sources) + 1  # fmt: skip
    assert np.all(both.standardisation.y_std == 1.0) and np.all(both.standardisation.y_mean == 0)
    with pytest.raises(ValueError, match="not the collision detector"):
        with_visited_states(datasets["kl"], [ep])


def test_dataset_checks_its_episodes(data):
    with pytest.raises(ValueError, match="expected K or L"):
        build_policy_dataset("KL", data["paths"][:1])
    with pytest.raises(ValueError, match="same environment"):
        build_policy_dataset("KL", [data["kl"][0], data["kl"][0]])


def test_dataset_file_round_trip_and_errors(datasets, tmp_path):
    ds = datasets["kl"]
    path = tmp_path / "kl.npz"
    save_dataset(ds, path)
    back = load_dataset(path)
    for name in ("X", "Y", "split", "source"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.sources == ds.sources and back.feature_names == ds.feature_names
    assert back.sha256 == ds.sha256
    with pytest.raises(DatasetError, match=r"^\S*missing\.npz: no such file$"):
        load_dataset(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(DatasetError, match=r"bad\.npz: not a NASFM dataset file"):
        load_dataset(bad)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DatasetError, match=r"cut\.npz: "):
        load_dataset(cut)


# ----------------------------------------------------------------------------- models on data


def test_model_files_round_trip_with_identical_predictions(datasets, tmp_path):
    config = TrainConfig(epochs=2)
    cases = [("policy", "kl", n) for n in ("naive", "linear", "mlp3", "mlp5")]
    cases += [("collision", "collision", n) for n in ("naive", "logistic", "mlp2", "mlp3")]
    for kind, key, name in cases:
        ds = datasets[key]
        model = fit(kind, name, ds, config)
        path = save_model(model, tmp_path)
        assert path.name == f"{kind}-{ds.stage}-{name}.npz"
        back = load_model(tmp_path / f"{kind}-{ds.stage}-{name}")  # the suffix may be left out
        np.testing.assert_array_equal(back.predict(ds.X), model.predict(ds.X))
        if kind == "collision":
            np.testing.assert_array_equal(back.predict_proba(ds.X), model.predict_proba(ds.X))
        assert back.metadata["metrics"] == model.metadata["metrics"]
        assert back.metadata["dataset"]["sha256"] == ds.sha256
        assert back.metadata["training"]["wall_time_s"] >= 0
        assert back.layout == ds.layout and back.feature_names == ds.feature_names
    with pytest.raises(ModelFileError, match=r"nothing\.npz: no such file"):
        load_model(tmp_path / "nothing.npz")


def test_a_model_refuses_data_of_another_layout(datasets, tmp_path):
    model = fit("policy", "linear", datasets["kl"])
    save_model(model, tmp_path)
    loaded = load_model(tmp_path / "policy-KL-linear.npz")
    check_layout(loaded, datasets["kl"])
    with pytest.raises(LayoutMismatchError) as err:
        check_layout(loaded, datasets["ab"])
    msg = str(err.value)
    assert "\n" not in msg and "policy-KL-linear.npz" in msg
    assert "'full' (15 features)" in msg and "'vertical' (13 features)" in msg
    with pytest.raises(LayoutMismatchError, match="policy-KL-linear.npz: expects layout 'full'"):
        loaded.predict(datasets["ab"].X)


def test_training_is_deterministic(datasets):
    config = TrainConfig(epochs=3, seed=7)
    a = fit("policy", "mlp5", datasets["kl"], config)
    b = fit("policy", "mlp5", datasets["kl"], config)
    c = fit("policy", "mlp5", datasets["kl"], config.model_copy(update={"seed": 8}))
    for (k, va), vb in zip(
        a.module.state_dict().items(), b.module.state_dict().values(), strict=True
    ):
        assert torch.equal(va, vb), k
    assert not torch.equal(a.module.net[0].weight, c.module.net[0].weight)
    hist = a.metadata["training"]["history"]
    assert len(hist["train_loss"]) == len(hist["val_loss"]) == 3
    assert hist == b.metadata["training"]["history"]


def test_early_stopping_stops_and_keeps_the_best_epoch(datasets):
    config = TrainConfig(epochs=60, early_stopping=True, patience=2, lr=0.05)
    model = fit("collision", "mlp2", datasets["collision"], config)
    training = model.metadata["training"]
    assert training["epochs_run"] < 60
    assert training["best_epoch"] == int(np.argmin(training["history"]["val_loss"]))


# ----------------------------------------------------------------------------- learning learns


@pytest.fixture(scope="session")
def follow_kl():
    """A KL set from the follow-me controller: cheap, diverse, and deterministic (see below)."""
    pairs = [("K", i) for i in (*range(40), *range(70, 78), *range(85, 93))]
    pairs += [("L", i) for i in (*range(40), *range(90, 98), *range(110, 118))]
    return build_policy_dataset("KL", _episodes(pairs, "follow", max_steps=60))


def test_mlp_policies_learn(follow_kl):
    # The expert's MPPI commands are mostly sampling noise frame to frame (linear skill ≈ 0.08
    # on 40 episodes), so a test-sized expert set cannot rank the models; the follow-me law
    # (a PD law toward an offset rotated by the walking direction) is learnable and nonlinear.
    result = train_all("policy", follow_kl, epochs=150, models=["naive", "linear", "mlp3", "mlp5"])
    test = {name: m["test"]["mse"] for name, m in result.metrics.items()}
    assert test["mlp3"] < test["linear"] < test["naive"]
    assert test["mlp5"] < 0.5 * test["naive"]


def test_path_predictors_learn(datasets):
    result = train_all("predictor", datasets["paths"], epochs=100)
    test = {name: m["test"]["mse"] for name, m in result.metrics.items()}
    # Walking by the social force is nearly linear: linear extrapolation is close to the best
    # possible here, and the MLPs match it (see the learning report) but need not beat it.
    assert test["linear"] < 0.05 * test["naive"]
    assert test["mlp5"] < 0.05 * test["naive"]
    assert test["mlp5"] < 1.6 * test["linear"]


def test_collision_detectors_learn(datasets):
    result = train_all("collision", datasets["collision"], epochs=100)
    m = result.metrics
    for name in ("mlp2", "mlp3"):
        assert m[name]["test"]["accuracy"] > m["naive"]["test"]["accuracy"], name
        assert m[name]["test"]["recall"] >= 0.8, name
        assert m[name]["test"]["roc_auc"] > 0.9, name
    assert m["naive"]["test"]["recall"] == 0.0


# ----------------------------------------------------------------------------- run-time modules


def test_learned_path_predictor_batched_matches_the_recording(datasets, data, tmp_path):
    model = fit("predictor", "mlp3", datasets["paths"], TrainConfig(epochs=2))
    save_model(model, tmp_path)
    path_model = load_path_predictor(tmp_path / "predictor-paths-mlp3.npz", numpy=False).model
    inc = datasets["paths"].X[:7]
    assert path_model.predict(inc).shape == (7,)
    np.testing.assert_array_equal(path_model.predict(inc), model.predict(inc)[:, 0])

    eps = data["paths"][:3]
    T = 80
    pred = LearnedPathPredictor(path_model)
    worlds = [episode_world(ep) for ep in eps]

    def frame(t):  # a B = 3 batch at frame t
        w = concat([take(wd, [t]) for wd in worlds])
        return w.replace(step=np.full(3, t))

    pred.reset(frame(0))
    stepped = np.stack([pred.predict(frame(t)) for t in range(T)], axis=1)  # (3, T, 2)
    calls = []
    real_predict = pred.model.predict
    pred.model.predict = lambda x: calls.append(len(x)) or real_predict(x)
    again = pred.predict(frame(T - 1))  # a second call in the same frame changes nothing
    np.testing.assert_array_equal(again, stepped[:, -1])
    assert calls == []  # ... and does not run the model again
    moved = frame(T - 1)
    moved = moved.replace(people_pos=moved.people_pos + 0.5)  # another world, same frame
    assert not np.array_equal(pred.predict(moved), again) and calls == [6]
    pred.model.predict = real_predict
    for b, ep in enumerate(eps):
        track = pred.predict_track(ep.companion_pos[:T], ep.companion_vel[:T])
        np.testing.assert_allclose(stepped[b], track, atol=1e-6)  # float32 batches
        cv = ep.companion_pos[:10] + ep.companion_vel[:10] * 1.0
        np.testing.assert_allclose(stepped[b, :10], cv)  # constant velocity before 11 frames
    # the learned predictor feeds f_g of a policy dataset and is recorded there
    learned = load_path_predictor(tmp_path / "predictor-paths-mlp3.npz", numpy=False)
    ds = build_policy_dataset("AB", data["ab"], predictor=learned)
    assert ds.predictor["name"] == "learned" and len(ds.predictor["sha256"]) == 64
    cv = build_policy_dataset("AB", data["ab"])
    g = slice(3, 6)
    assert not np.allclose(ds.X[:, g], cv.X[:, g])
    np.testing.assert_array_equal(np.delete(ds.X, [3, 4, 5], axis=1), np.delete(cv.X, g, axis=1))


def test_collision_detector_from_forces_and_velocity(datasets, tmp_path):
    ds = datasets["collision"]
    save_model(fit("collision", "mlp2", ds, TrainConfig(epochs=2)), tmp_path)
    det = load_collision_detector(tmp_path / "collision-collision-mlp2.npz")
    p = det.predict_proba(ds.X[:, :3], ds.X[:, 3:])
    assert p.shape == (ds.samples,) and np.all((p >= 0) & (p <= 1))
    np.testing.assert_array_equal(det.predict(ds.X[:, :3], ds.X[:, 3:]), p > 0.5)
    with pytest.raises(ValueError, match="kind .predictor. model is needed"):
        load_path_predictor(tmp_path / "collision-collision-mlp2.npz")
    with pytest.raises(ValueError, match="not a path predictor"):
        PathModel(det.model)


# ----------------------------------------------------------------------------- CLI


def test_cli_builds_and_trains(data, tmp_path):
    runner = CliRunner()
    out = tmp_path / "col.npz"
    res = runner.invoke(app, ["dataset", "build", "--stage", "collision", "--episodes",
                              str(data["dir"]), "--out", str(out), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["features"] == 6 and summary["episodes"] == len(COLLISION)
    models = tmp_path / "models"
    res = runner.invoke(app, ["train", "collision", "--dataset", str(out), "--out", str(models),
                              "--models", "naive,mlp2", "--epochs", "2", "--quiet"],
                         env={"COLUMNS": "200"})  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "mlp2" in res.stdout and "acc test" in res.stdout
    assert (models / "collision-collision-mlp2.npz").is_file()
    assert (models / "collision-collision-naive.npz").is_file()
    report = json.loads((models / "collision-collision-metrics.json").read_text())
    assert set(report["models"]) == {"naive", "mlp2"}
    # --episodes DIR [DIR ...]: several folders
    for folder, names in (("a", ["Paths-0000", "Paths-0001"]), ("b", ["Paths-0040", "Paths-0050"])):
        (tmp_path / folder).mkdir()
        for name in names:
            shutil.copy(data["dir"] / f"{name}.parquet", tmp_path / folder)
    res = runner.invoke(app, ["dataset", "build", "--stage", "paths", "--episodes",
                              str(tmp_path / "a"), str(tmp_path / "b"), "--out",
                              str(tmp_path / "paths.npz"), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["episodes"] == 4
    assert load_dataset(tmp_path / "paths.npz").counts()["test"] > 0


def test_cli_reports_missing_inputs_in_one_line(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["train", "policy", "--dataset", str(tmp_path / "none.npz"),
                              "--out", str(tmp_path / "m")])  # fmt: skip
    assert res.exit_code == 1
    assert res.stderr.strip() == f"error: {tmp_path / 'none.npz'}: no such file"
    build = ["dataset", "build", "--stage", "KL", "--out", str(tmp_path / "x.npz"), "--episodes"]
    res = runner.invoke(app, [*build, str(tmp_path / "nodir")])
    assert res.exit_code == 1
    assert len(res.stderr.strip().splitlines()) == 1 and "nodir" in res.stderr
    (tmp_path / "empty").mkdir()
    res = runner.invoke(app, [*build, str(tmp_path / "empty")])
    assert res.exit_code == 1 and "no episode files of stage KL" in res.stderr
