"""``Real`` environments cut out of recorded scenes, and flown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.control import make_controller
from nasfm.people.importers import read_csv
from nasfm.people.real import DRONE_HEIGHT, real_envs
from nasfm.people.tracks import save_recording
from nasfm.sim.rollout import rollout
from nasfm.world.spec import load_env

runner = CliRunner()


def _scene(tmp_path):
    """10 Hz for 25 s: a and b walk side by side 3 m apart, c walks 60 m away, d appears at
    8 s beside a, e stands 2 m from a the whole time."""
    rows = []
    for k in range(251):
        t = k / 10.0
        rows += [f"{t},a,{1.0 * t:.3f},0", f"{t},b,{1.0 * t:.3f},3", f"{t},c,{0.8 * t:.3f},60",
                 f"{t},e,2,-2"]  # fmt: skip
        if t >= 8.0:
            rows.append(f"{t},d,{1.0 * t:.3f},1.5")
    path = tmp_path / "walk.csv"
    path.write_text("time,id,x,y\n" + "\n".join(rows) + "\n")
    return read_csv(path)


def test_real_envs_pick_walkers_and_the_people_around_them(tmp_path):
    rec = _scene(tmp_path)
    envs = real_envs([rec], window_s=20.0)
    names = {e.meta.name: e for e in envs}
    pieces = {str(rec.person[rec.piece_bounds()[p]]): p for p in range(rec.pieces)}
    # walkers a, b and c are companions; e stands; d is not recorded over a whole window
    assert set(names) == {f"Real-walk-{pieces[w]:04d}" for w in "abc"}
    a = names[f"Real-walk-{pieces['a']:04d}"]
    assert a.meta.type == "Real" and a.time_limit == 20.0 and not a.walls and a.bounds is None
    track = np.asarray(a.companion.track.positions)
    assert len(track) == 600 and np.allclose(track[:, 0], np.arange(600) / 30.0, atol=1e-3)
    starts = sorted(tuple(b.start) for b in a.bots)
    assert starts == [(0.0, 3.0), (2.0, -2.0)]  # b and e; c is 60 m away, d came late
    assert not names[f"Real-walk-{pieces['c']:04d}"].bots
    x, y, z = a.drone.position
    assert (x, y) == pytest.approx((0.0, -1.6)) and z == DRONE_HEIGHT  # right of +x heading
    assert len(real_envs([rec], window_s=20.0, count=1)) == 1
    assert real_envs([rec], window_s=30.0) == []  # nobody is recorded for 30 s


def test_real_environments_are_flown_along_their_recordings(tmp_path):
    rec = _scene(tmp_path)
    folder = tmp_path / "people"
    save_recording(rec, folder / f"{rec.name}.parquet")
    out = tmp_path / "envs"
    ok = runner.invoke(app, ["env", "generate", "--type", "Real", "--people", str(folder),
                             "--out", str(out), "--window", "10", "-n", "2"])  # fmt: skip
    assert ok.exit_code == 0, ok.output
    files = sorted(out.glob("Real-*.yaml"))
    assert len(files) == 2 and "wrote 2 Real environment file(s)" in ok.output
    spec = load_env(files[0])
    (ep,) = rollout([spec], make_controller("follow"))
    assert ep.outcome.name == "REACHED" and len(ep.drone_pos) == 300  # home at 9.97 s
    np.testing.assert_allclose(ep.people_pos[:, 0], np.asarray(spec.companion.track.positions),
                               atol=1e-12)  # fmt: skip
    bad = runner.invoke(app, ["env", "generate", "--type", "Real", "--out", str(out)])
    assert bad.exit_code == 1 and "--type Real needs --people DIR" in bad.stderr


def test_table_8_6_compares_with_the_simulated_type(tmp_path):
    from nasfm.report.real import real_section

    def row(controller, metric, contacts):
        return {"controller": controller, "episodes": 4, "mean_metric": metric, "ci95": 0.02,
                "episodes_with_contact": contacts, "contacts_person": contacts,
                "min_bystander_m": 1.1, "mean_bystander_m": 4.2,
                "frac_in_personal_space": 0.0, "success_rate": 1.0}  # fmt: skip

    study = tmp_path / "predictors.md"
    study.write_text("## Path predictor on real walkers (beyond the thesis)\n\nchosen: cv\n")
    real = {"people": "sdd", "envs": ["Real-a-0000"] * 4,
            "predictor": {"name": "cv", "reason": "no learned model beat it"},
            "predictor_report": str(study),
            "summary": [row("expert", 0.95, 0), row("mlp3", 0.80, 0),
                        row("mlp5", 0.9, 1)]}  # fmt: skip
    sim = [{"stage": "KL", "env_type": "L", "controller": c, "mean_metric": m}
           for c, m in (("expert", 0.97), ("mlp3", 0.85), ("mlp5", 0.9))]  # fmt: skip
    md = "\n".join(real_section(real, sim))
    assert "met by `mlp3`" in md  # 0.80 / 0.85 = 0.94, no contact; mlp5 touched someone
    assert "| mlp3 | 4 | 0.800 | 0.020 | 0.941 | 0 | 0 |" in md
    assert "### Path predictor on real walkers" in md and "**cv**" in md
    assert "skipped" in "\n".join(real_section(None, sim))


def test_the_pipeline_stage_imports_chooses_a_predictor_and_flies_table_8_6(tmp_path, monkeypatch):
    import deploy_models
    from nasfm.people import study
    from nasfm.pipeline.real import real_people
    from nasfm.pipeline.runner import Runner
    from test_people import SCALES, _walks

    # three SDD scenes (the study's train / val / test), two walkers each, 22 s at 30 fps
    root = tmp_path / "sdd"
    root.mkdir()
    (root / "estimated_scales.yaml").write_text(SCALES + "s3:\n   video0:\n      scale: 0.05\n"
                                                "      certainty: 1.0\n")  # fmt: skip
    for scene, video in (("s1", "video0"), ("s2", "video3"), ("s3", "video0")):
        scale = 0.02 if scene == "s2" else 0.05
        lines = []
        for tid, y in ((0, 0.0), (1, 3.0)):
            for k in range(660):
                x0, y0 = round((1.0 * k / 30.0) / scale), round(1000 - y / scale)  # y down
                lines.append(f'{tid} {x0} {y0} {x0 + 10} {y0 + 20} {k} 0 0 0 "Pedestrian"')
        folder = root / scene / video
        folder.mkdir(parents=True)
        (folder / "annotations.txt").write_text("\n".join(lines) + "\n")
    sim = [("sim-train", xy) for _, xy in _walks(5, n=6)] + [("sim-val", _walks(6, n=2)[0][1])]
    monkeypatch.setattr(study, "simulated_tracks", lambda *a, **k: sim)
    models = deploy_models.train(tmp_path / "models")
    runner = Runner(tmp_path / "cache", 1, lambda _m: None)
    real = real_people(root, tmp_path / "out", models, 2, True, 0, {"models": "x"}, runner)
    assert len(list((tmp_path / "out" / "people").glob("*.parquet"))) == 3
    assert len(real["envs"]) == 2 and real["predictor"]["name"]
    rows = {s["controller"]: s for s in real["summary"]}
    assert set(rows) == {"expert", "asfm", "follow", "mlp3", "mlp3 + safety filter"}
    assert all(s["episodes"] == 2 and s["env_type"] == "Real" for s in rows.values())
    assert real["learned_rows"] == ["mlp3", "mlp3 + safety filter"]
    assert Path(real["predictor_report"]).is_file()
    # the predictor chosen by the worst of every scene held out, each fold cached on its own
    per_scene = real["predictor_folds"]["choice"]["per_scene"]
    assert sorted(per_scene) == ["s1", "s2", "s3"]
    assert max(r["ratio"] for r in per_scene.values()) <= 1.0
    assert real["predictor"]["rule"] == "worst held-out scene"
    folds = [f for f in (tmp_path / "cache").glob("people-fold-*.json") if "sha256" not in f.name]
    assert len(folds) == 3
