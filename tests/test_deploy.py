"""Deployment without a transport: ONNX export, the ONNX runtime, the controller core."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

import deploy_models
from nasfm.cli import app
from nasfm.config import SimParams
from nasfm.deploy.core import ControllerCore, CoreParams
from nasfm.deploy.onnx import export_folder
from nasfm.learn.fastmlp import FastModel
from nasfm.learn.learned import parse_learned
from nasfm.learn.models import load_model, save_model
from nasfm.learn.modelset import ModelSet
from nasfm.learn.onnx_model import OnnxModel
from nasfm.sim.engine import step
from nasfm.sim.state import from_specs
from nasfm.stages import find_model_file, stage_of_type
from nasfm.world.generate import generate
from nasfm.world.spec import save_env

DT = SimParams().dt  # s, the default time step

ALL = {
    "policy": ("naive", "linear", "mlp3"),
    "predictor": ("mlp3",),
    "collision": ("naive", "logistic", "mlp2"),
}


def _learned(arg):
    """The learned controller of ``nasfm:ARG`` (as ``--controller`` builds it)."""
    return parse_learned(arg).build()


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """``all``: several models of each kind (npz + onnx); ``set``: one of each (npz + onnx)."""
    root = tmp_path_factory.mktemp("models")
    every = deploy_models.train(root / "all", ALL)
    export_folder(every, every)
    one = root / "set"
    one.mkdir()
    for stem in ("policy-KL-mlp3", "predictor-paths-mlp3", "collision-collision-mlp2"):
        for suffix in (".npz", ".onnx"):
            shutil.copy(every / f"{stem}{suffix}", one)
    return {"all": every, "set": one}


# ----------------------------------------------------------------------------- ONNX


def test_onnx_outputs_equal_the_numpy_path(models):
    rng = np.random.default_rng(3)
    files = sorted(models["all"].glob("*.npz"))
    assert len(files) == 7
    for path in files:
        fast = FastModel(load_model(path))
        onnx_model = OnnxModel(path.with_suffix(".onnx"))
        X = rng.normal(0, 2, (257, len(fast.feature_names)))
        assert onnx_model.stem == fast.stem and onnx_model.layout == fast.layout
        assert onnx_model.feature_names == fast.feature_names
        if fast.is_classifier:
            np.testing.assert_allclose(onnx_model.predict_proba(X), fast.predict_proba(X),
                                       rtol=0, atol=1e-6)  # fmt: skip
            np.testing.assert_array_equal(onnx_model.predict(X), fast.predict(X))
            assert onnx_model.threshold == 0.5
        else:
            np.testing.assert_allclose(onnx_model.predict(X), fast.predict(X), rtol=0, atol=1e-6)


def test_onnx_metadata_names_kind_stage_and_layout(models):
    m = OnnxModel(models["all"] / "predictor-paths-mlp3.onnx")
    assert (m.kind, m.stage, m.name, m.layout) == ("predictor", "paths", "mlp3", "increments")
    assert m.metadata["dataset"]["window"] == 10
    assert m.metadata["dataset"]["horizon_frames"] == 30
    p = OnnxModel(models["all"] / "policy-KL-linear.onnx")
    assert p.layout == "full" and len(p.feature_names) == 15
    assert p.target_names == ("a_x", "a_y", "a_z")


def test_cli_exports_onnx_and_refuses_bad_folders(models, tmp_path):
    out = tmp_path / "onnx"
    result = CliRunner().invoke(app, ["export", "onnx", str(models["set"]), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "collision-collision-mlp2.onnx",
        "policy-KL-mlp3.onnx",
        "predictor-paths-mlp3.onnx",
    ]
    missing = CliRunner().invoke(app, ["export", "onnx", str(tmp_path / "nope"), "--out", str(out)])
    assert missing.exit_code == 1
    assert missing.output.strip().splitlines() == [
        f"error: {tmp_path / 'nope'}: no such model folder"
    ]


def test_a_variant_keeps_its_name_through_the_export(models, tmp_path):
    """``policy-KL-mlp3-dagger`` (model mlp3) is its own .onnx file, beside the plain mlp3."""
    folder = tmp_path / "variant"
    folder.mkdir()
    plain = load_model(models["all"] / "policy-KL-mlp3.npz")
    other = deploy_models.train(tmp_path / "other", {"policy": ("mlp3",)})
    variant = load_model(other / "policy-KL-mlp3.npz")
    save_model(plain, folder)
    save_model(variant, folder / "policy-KL-mlp3-dagger.npz")
    written = export_folder(folder, folder)
    assert sorted(p.name for p in written) == ["policy-KL-mlp3-dagger.onnx", "policy-KL-mlp3.onnx"]
    X = np.random.default_rng(4).normal(0, 2, (64, 15))
    for stem, model in (("policy-KL-mlp3", plain), ("policy-KL-mlp3-dagger", variant)):
        np.testing.assert_allclose(OnnxModel(folder / f"{stem}.onnx").predict(X),
                                   FastModel(model).predict(X), rtol=0, atol=1e-6)  # fmt: skip
    picked = ModelSet.load(folder, fmt="onnx", policy="mlp3-dagger").policy
    assert picked.path.name == "policy-KL-mlp3-dagger.onnx"


def test_the_environments_stage_picks_the_policy_among_several(models, tmp_path):
    """A folder of every stage's policies: the env type's stage decides; a full name wins."""
    folder = tmp_path / "stages"
    folder.mkdir()
    onnx_bytes = (models["all"] / "policy-KL-mlp3.onnx").read_bytes()
    for stage in ("KL", "Lab"):
        for name in ("mlp3", "mlp5"):
            (folder / f"policy-{stage}-{name}.onnx").write_bytes(onnx_bytes)
    assert stage_of_type("Lab") == "Lab" and stage_of_type("K") == "KL"
    assert stage_of_type("C") == "KL" and stage_of_type("Paths") is None
    pick = find_model_file
    assert pick(folder, "policy", ".onnx", stage="Lab").name == "policy-Lab-mlp5.onnx"
    assert pick(folder, "policy", ".onnx", "mlp3", stage="KL").name == "policy-KL-mlp3.onnx"
    assert pick(folder, "policy", ".onnx", "policy-KL-mlp5", "Lab").name == "policy-KL-mlp5.onnx"
    with pytest.raises(ValueError, match="several policy models fit .*: name one"):
        pick(folder, "policy", ".onnx")
    with pytest.raises(ValueError, match="several policy models fit"):
        pick(folder, "policy", ".onnx", "mlp3")
    with pytest.raises(ValueError, match=r"no model named 'mlp4' \(its policy models: "):
        pick(folder, "policy", ".onnx", "mlp4", "KL")
    assert pick(folder, "predictor", ".onnx") is None


def test_a_bad_onnx_file_is_one_line(tmp_path):
    bad = tmp_path / "policy-KL-mlp3.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(ValueError, match=r"policy-KL-mlp3\.onnx: cannot be read") as err:
        OnnxModel(bad)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- the core


def _feed(core: ControllerCore, world, t: float) -> None:
    core.observe_drone(t, world.drone_pos[0], world.drone_vel[0])
    for i in range(core.people):
        core.observe_person(i, t, world.people_pos[0, i], world.people_vel[0, i])


def _fly_core_beside_sim(core: ControllerCore, controller, env, frames: int):
    """Step the simulator with the sim controller's command; return both commands per frame."""
    world = from_specs([env])
    controller.reset(world)
    sim_cmd, core_cmd = [], []
    for t in range(frames):
        accel = controller.act(world)
        _feed(core, world, t * DT)
        cmd = core.command(t * DT)
        sim_cmd.append(accel[0])
        core_cmd.append(cmd.accel)
        world = step(world, accel)
    return np.array(sim_cmd), np.array(core_cmd)


@pytest.mark.parametrize(
    ("env", "safety"),
    [(generate("K", 0, 0), False), (generate("Lab", 0, 0), False), (generate("L", 0, 0), True)],
    ids=["K", "Lab", "L+safety"],
)
def test_the_core_gives_the_simulators_commands(models, env, safety):
    controller = _learned(f"{models['set']},safety={'on' if safety else 'off'}")
    params = CoreParams(area=False, safety=safety)
    core = ControllerCore(env, ModelSet.load(models["set"], fmt="npz"), params)
    sim_cmd, core_cmd = _fly_core_beside_sim(core, controller, env, 90)
    assert np.abs(sim_cmd).max() > 0.1  # the models do something
    np.testing.assert_allclose(core_cmd, sim_cmd, rtol=0, atol=1e-9)


def test_the_core_runs_the_same_from_onnx_files(models):
    env = generate("K", 1, 0)
    npz = ControllerCore(env, ModelSet.load(models["set"], fmt="npz"))
    onnx_core = ControllerCore(env, ModelSet.load(models["set"], fmt="onnx"))
    a, b = _fly_core_beside_sim(npz, _learned(str(models["set"])), env, 60)
    c, d = _fly_core_beside_sim(onnx_core, _learned(str(models["set"])), env, 60)
    np.testing.assert_allclose(d, b, rtol=0, atol=1e-9)


def test_the_core_waits_for_every_input_then_hovers_on_stale_input(models):
    env = generate("D", 0, 0)  # bots: every one of them must be seen
    core = ControllerCore(env, ModelSet.load(models["set"], fmt="onnx"), CoreParams(max_age=0.25))
    world = from_specs([env])
    assert core.people == world.people_pos.shape[1] > 2
    core.observe_drone(0.0, world.drone_pos[0], world.drone_vel[0])
    for i in range(core.people - 1):
        core.observe_person(i, 0.0, world.people_pos[0, i], world.people_vel[0, i])
        early = core.command(0.0)  # hover, never nothing: the drone must not fly on
        assert early.hover and early.reason == f"waiting for: {', '.join(core.names[i + 2 :])}"
        np.testing.assert_array_equal(early.velocity, np.zeros(3))
    core.observe_person(core.people - 1, 0.0, world.people_pos[0, -1], world.people_vel[0, -1])
    assert not core.command(0.1).hover
    late = core.command(0.26)
    assert late.hover and late.reason.startswith("stale: ")
    np.testing.assert_array_equal(late.accel, np.zeros(3))
    np.testing.assert_array_equal(late.velocity, np.zeros(3))
    # fresh people but an old drone: still hover, and it says the drone
    for i in range(core.people):
        core.observe_person(i, 1.0, world.people_pos[0, i], world.people_vel[0, i])
    assert core.command(1.0).reason == "stale: drone (1.000 s)"


def test_the_area_constraint_holds_against_a_policy_that_pulls_out(models):
    env = generate("K", 2, 0)
    hi = np.array([4.0, 4.0, 3.0])
    params = CoreParams(bounds=((-4.0, -4.0, 0.5), tuple(hi)))
    core = ControllerCore(env, ModelSet.load(models["set"], fmt="onnx"), params)
    pos, vel = np.array([1.5, 0.0, 2.0]), np.array([2.0, 0.0, 0.0])
    companion = np.array([12.0, 1.0])  # far outside: the follow law pulls the drone out
    braked = 0
    for t in range(300):
        core.observe_drone(t * DT, pos, vel)
        for i in range(core.people):
            core.observe_person(i, t * DT, companion, np.zeros(2))
        cmd = core.command(t * DT)
        assert np.all(np.abs(cmd.accel) <= 3.0) and np.linalg.norm(cmd.velocity) <= 3.0 + 1e-12
        braked += cmd.braked
        vel = vel + cmd.accel * DT
        pos = pos + vel * DT
        assert np.all(pos < hi), (t, pos)
    assert braked > 0 and pos[0] > hi[0] - 1.0  # it went to the edge and was held there


def test_the_core_runs_without_torch(models):
    script = f"""
import sys, json
sys.modules["torch"] = None
sys.modules["sklearn"] = None
import numpy as np
from nasfm.deploy.core import ControllerCore
from nasfm.learn.modelset import ModelSet
from nasfm.world.generate import generate
from nasfm.world.spec import save_env
core = ControllerCore(generate("K", 0, 0), ModelSet.load({str(models["set"])!r}, fmt="onnx"))
core.observe_drone(0.0, [0.0, -1.5, 2.2], [0.0, 0.0, 0.0])
core.observe_person(0, 0.0, [0.0, 0.0], [0.5, 0.0])
print(json.dumps(core.command(0.0).accel.tolist()))
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    core = ControllerCore(generate("K", 0, 0), ModelSet.load(models["set"], fmt="npz"))
    core.observe_drone(0.0, [0.0, -1.5, 2.2], [0.0, 0.0, 0.0])
    core.observe_person(0, 0.0, [0.0, 0.0], [0.5, 0.0])
    np.testing.assert_allclose(json.loads(out.stdout), core.command(0.0).accel, atol=1e-9)


def test_the_ros_commands_say_in_one_line_when_rospy_is_missing(tmp_path):
    env_file = tmp_path / "K.yaml"
    save_env(generate("K", 0, 0), env_file)
    path = [p for p in sys.path if "dist-packages" not in p]  # no system ROS by another route
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path),
           "NASFM_ROS_PYTHONPATH": str(tmp_path / "no-ros")}  # fmt: skip
    cmd = [sys.executable, "-c", "from nasfm.cli import main; main()", "ros", "sim", str(env_file)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ROS 1 (rospy) is not importable")


def test_a_command_that_needs_the_learning_stack_says_which_extra_without_it(models, tmp_path):
    """A deployment install (no torch): flying works; exporting .npz models names the extra."""
    script = """
import sys
sys.modules["torch"] = None
sys.modules["sklearn"] = None
from nasfm.cli import main
main()
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}

    def nasfm(*args):
        return subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                              text=True, env=env, timeout=120)  # fmt: skip

    env_file = tmp_path / "K.yaml"
    save_env(generate("K", 0, 0).model_copy(update={"time_limit": 2.0}), env_file)
    flown = nasfm("simulate", str(env_file), "--controller", "follow")
    assert flown.returncode == 0, flown.stderr
    out = nasfm("ros", "sim", "--help")
    assert out.returncode == 0, out.stderr
    out = nasfm("export", "onnx", str(models["set"]), "--out", str(tmp_path / "onnx"))
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert lines[0] == (
        "error: this command needs torch, which this install lacks: pip install 'nasfm[learn]'"
    )


def test_one_model_set_flies_the_exported_files_as_the_training_files(models):
    """``nasfm:DIR,format=onnx``: the same reader runs the .onnx files in the simulator."""
    env = generate("K", 1, 0)
    world = from_specs([env])
    npz = parse_learned(str(models["set"])).build()
    onnx_ctrl = parse_learned(f"{models['set']},format=onnx").build()
    assert onnx_ctrl.policy.path.suffix == ".onnx"
    npz.reset(world)
    onnx_ctrl.reset(world)
    for _ in range(20):
        a = npz.act(world)
        np.testing.assert_allclose(onnx_ctrl.act(world), a, rtol=0, atol=1e-6)
        world = step(world, a)
    with pytest.raises(ValueError, match="format= takes npz or onnx"):
        parse_learned(f"{models['set']},format=pt")


def test_a_predictor_shrunk_toward_constant_velocity_is_deployed_as_simulated(models, tmp_path):
    """A path model with ``cv_blend`` (the real-walker study's choice) predicts the same blend
    in the deployed core as in the simulator, from .npz and from its .onnx export."""
    folder = tmp_path / "blend"
    shutil.copytree(models["set"], folder)
    pred = load_model(folder / "predictor-paths-mlp3.npz")
    pred.metadata["cv_blend"] = {"weight": 0.5, "window": 10}
    save_model(pred, folder / "predictor-paths-mlp3.npz")
    export_folder(folder, folder)
    env = generate("K", 0, 0)
    plain, _ = _fly_core_beside_sim(
        ControllerCore(env, ModelSet.load(models["set"], fmt="npz"), CoreParams(area=False)),
        _learned(str(models["set"])), env, 90)  # fmt: skip
    for fmt in ("npz", "onnx"):
        core = ControllerCore(env, ModelSet.load(folder, fmt=fmt), CoreParams(area=False))
        sim_cmd, core_cmd = _fly_core_beside_sim(core, _learned(str(folder)), env, 90)
        np.testing.assert_allclose(core_cmd, sim_cmd, rtol=0, atol=1e-6 if fmt == "onnx" else 1e-9)
    assert np.abs(sim_cmd - plain).max() > 1e-4  # the blend changes what the drone does


def test_an_exported_file_never_lands_outside_its_folder(models, tmp_path):
    """A model whose name (read from its metadata) would be a path is refused in one line."""
    from nasfm.deploy.onnx import export_model

    model = load_model(models["all"] / "policy-KL-mlp3.npz")
    model.path = None
    model.metadata["stage"] = "../../outside"  # as a hand-edited file could say
    with pytest.raises(ValueError, match=r"\.\./\.\./outside"):  # refused, one line
        export_model(model, tmp_path / "out")
    assert not (tmp_path / "outside").exists() and not list(tmp_path.rglob("*.onnx"))
