"""The controller core under attack: malformed inputs (a seeded fuzz), a lying policy, lost input
on a fake clock, the geofence and pause; malformed model files refused in one line.

No ROS here: the core is transport-free (seconds, not minutes).
"""

from __future__ import annotations

import collections
import json
import math
import shutil

import numpy as np
import onnx
import pytest
from onnx import numpy_helper
from typer.testing import CliRunner

import deploy_models
from nasfm.cli import app
from nasfm.config import SimParams
from nasfm.deploy.core import ControllerCore, CoreParams
from nasfm.deploy.onnx import export_folder
from nasfm.learn.modelcheck import PROPS
from nasfm.learn.modelset import ModelSet
from nasfm.perception.features import LAYOUTS
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate
from nasfm.world.spec import save_env

DT = SimParams().dt  # s, one frame at the control rate
LIMITS = SimParams()  # the vehicle's limits every command must respect
T0 = 1000.0  # s, the stamps' origin (older stamps must stay >= 0)


class FakeClock:
    """A monotonic clock the test moves by hand, s."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """One tiny policy, predictor and detector (npz and onnx)."""
    folder = deploy_models.train(tmp_path_factory.mktemp("fuzz") / "models")
    export_folder(folder, folder)
    return folder


def _assert_safe(cmd) -> None:
    """Finite and within the vehicle's limits; hover is all zeros."""
    values = np.concatenate([cmd.accel, cmd.velocity, cmd.body_velocity])
    assert np.isfinite(values).all(), cmd
    assert np.abs(cmd.accel).max() <= LIMITS.a_max + 1e-9, cmd
    assert np.linalg.norm(cmd.velocity) <= LIMITS.v_max + 1e-9, cmd
    assert np.linalg.norm(cmd.body_velocity) <= LIMITS.v_max + 1e-9, cmd
    if cmd.hover:
        assert not values.any(), cmd


# ----------------------------------------------------------------------------- the fuzz


class Liar:
    """The real policy, but once armed some of its answers are NaN, infinite, huge or of the
    wrong shape (what a broken backend or a corrupted model might give)."""

    def __init__(self, model, rng) -> None:
        self.__dict__.update(model=model, rng=rng, armed=False, lies=collections.Counter())

    def __getattr__(self, name):
        return getattr(self.__dict__["model"], name)

    def predict(self, X):
        out = self.model.predict(X)
        if not self.armed or self.rng.random() > 0.05:
            return out
        lie = str(self.rng.choice(["nan", "inf", "huge", "shape"]))
        self.lies[lie] += 1
        if lie == "shape":
            return np.zeros((out.shape[0], 5))
        return np.full_like(out, {"nan": np.nan, "inf": -np.inf, "huge": 1e300}[lie])


#: corruption -> the check that must refuse it (None: accepted, or refused as out of order)
CORRUPTIONS = {
    "nan position": "not finite",
    "inf velocity": "not finite",
    "huge position": "out of range",
    "huge velocity": "out of range",
    "short position": "not a vector",
    "text velocity": "not a vector",
    "wrong frame": "frame",
    "nan stamp": "stamp",
    "inf stamp": "stamp",
    "negative stamp": "stamp",
    "huge stamp": "stamp",
    "repeated stamp": "repeated stamp",
    "older stamp": "stamp out of order",
    "future stamp": None,
    "nan orientation": "not finite",
    "non-unit orientation": "orientation",
}
DRONE_ONLY = ("nan orientation", "non-unit orientation")
COMMON = [c for c in CORRUPTIONS if c != "future stamp"]


def _corrupt(what: str, rng, stamp: float, prev: float, pos, vel, quat, frame: str):
    """(stamp, position, velocity, orientation, frame) of a message with one corruption."""
    pos, vel, quat = np.array(pos, float), np.array(vel, float), np.array(quat, float)
    scale = 10.0 ** rng.uniform(4, 300)
    if what == "nan position":
        pos[rng.integers(len(pos))] = np.nan
    elif what == "inf velocity":
        vel[rng.integers(len(vel))] = rng.choice([np.inf, -np.inf])
    elif what == "huge position":
        pos[rng.integers(len(pos))] = scale
    elif what == "huge velocity":
        vel[rng.integers(len(vel))] = -scale
    elif what == "short position":
        pos = pos[:1]
    elif what == "text velocity":
        vel = "fast"
    elif what == "wrong frame":
        frame = str(rng.choice(["map", "", "World", "odom"]))
    elif what.endswith("stamp"):
        stamp = {"nan stamp": np.nan, "inf stamp": np.inf, "negative stamp": -rng.uniform(0, 9),
                 "huge stamp": 1e20, "repeated stamp": prev,
                 "older stamp": prev - rng.uniform(1e-3, 0.5),
                 "future stamp": stamp + rng.uniform(0.5, 50.0)}[what]  # fmt: skip
    elif what == "nan orientation":
        quat[rng.integers(4)] = np.nan
    elif what == "non-unit orientation":
        quat = quat * rng.choice([0.0, 0.5, 2.0, 1e6])
    return stamp, pos, vel, quat, frame


def _send(core, slot, msg):
    stamp, pos, vel, quat, frame = msg
    if slot == 0:
        return core.observe_drone(stamp, pos, vel, quat, frame)
    return core.observe_person(slot - 1, stamp, pos, vel, frame)


def _truth(world, slot, rng, outside: bool):
    """A clean (position, velocity, orientation) of input ``slot`` (the drone: maybe outside
    the area, yawed)."""
    if slot == 0:
        pos = world.drone_pos[0] + rng.normal(0, 0.2, 3)
        if outside:
            pos[rng.integers(3)] += rng.choice([-1.0, 1.0]) * 40.0
        yaw = rng.uniform(-math.pi, math.pi)
        quat = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        return pos, world.drone_vel[0] + rng.normal(0, 0.5, 3), quat
    i = slot - 1
    return world.people_pos[0, i] + rng.normal(0, 0.1, 2), rng.normal(0, 1.0, 2), (0, 0, 0, 1)


def test_the_fuzz_never_gets_a_bad_command_out_and_every_cause_is_said(models):
    """≥ 10,000 malformed messages (seed 31) to the core flying environment D (6 bots) with a
    lying policy: every command finite and within the limits, hover whenever an input's
    last message was refused or is stale, each refusal for exactly its reason, each cause
    said, and the core flies normally again once the input is clean."""
    rng = np.random.default_rng(31)
    env = generate("D", 0, 0)
    world = from_specs([env])
    files = ModelSet.load(models, fmt="onnx")
    liar = Liar(files.policy, rng)
    clock = FakeClock()
    bounds = ((-25.0, -25.0, 0.2), (25.0, 25.0, 6.0))
    core = ControllerCore(env, ModelSet(files.folder, liar, files.predictor, files.detector),
                          CoreParams(bounds=bounds), clock=clock)  # fmt: skip
    liar.armed = True
    slots = len(core.names)
    malformed, refused, said = collections.Counter(), collections.Counter(), []
    outcomes = collections.Counter()  # commands: flown, hover, returning
    t, frame, gap = T0, 0, 0
    while sum(malformed.values()) < 10_000:
        frame += 1
        t += DT
        clock.t += DT
        if gap == 0 and rng.random() < 0.01:  # a stale gap: nothing arrives for a while
            gap = int(rng.integers(3, 15))
            malformed["stale gap"] += 1
        gap = max(gap - 1, 0)
        dirty = rng.random() < 0.5
        for slot in [] if gap else rng.permutation(slots):
            pos, vel, quat = _truth(world, slot, rng, outside=rng.random() < 0.03)
            msg = (t, pos, vel, quat, "world")
            prev = float(core.stamps[slot])
            what = None
            if dirty and rng.random() < 0.6:
                what = str(rng.choice(COMMON))
                if rng.random() < 0.002:  # rare: it holds the input for restart_after
                    what = "future stamp"
                if what in DRONE_ONLY and slot != 0:
                    what = "nan position"
                if what in ("repeated stamp", "older stamp") and not (np.isfinite(prev)
                                                                      and prev <= t):  # fmt: skip
                    what = "nan stamp"  # (behind a future stamp: nothing to repeat)
                msg = _corrupt(what, rng, t, prev, pos, vel, quat, "world")
                malformed[what] += 1
            fault = _send(core, slot, msg)
            expected = CORRUPTIONS.get(what) if what else None
            if expected is not None:
                assert fault is not None and fault.key == f"{core.names[slot]}: {expected}", (
                    what, fault)  # fmt: skip
                refused[expected] += 1
            elif fault is not None:  # a clean (or future) stamp behind a future one
                assert fault.key.endswith(("stamp out of order", "repeated stamp")), fault
        if rng.random() < (0.1 if core.paused else 0.004):  # a pause of some 10 frames
            cmd = core.pause(not core.paused)
            if cmd is not None:
                _assert_safe(cmd)
        now = t
        if rng.random() < 0.03:
            now = float(rng.choice([np.nan, 1e20, t - rng.uniform(0.01, 0.5)]))
            malformed["bad clock"] += 1
        cmd = core.command(now)
        _assert_safe(cmd)
        if core.paused:
            assert cmd.hover and cmd.reason == "paused"
        elif core.refused:
            assert cmd.hover, cmd
        if not cmd.hover:  # flown on fresh inputs only
            ages = now - core.stamps
            assert np.all(np.abs(ages) <= core.params.max_age + 1e-9), (ages, cmd)
        if cmd.returning:
            assert np.linalg.norm(cmd.velocity) <= core.params.return_speed + 1e-12
        outcomes["hover" if cmd.hover else "returning" if cmd.returning else "flown"] += 1
        dog = core.watchdog()
        if dog is not None:
            _assert_safe(dog)
            assert dog.hover
        said += core.pop_reports()
    assert frame < 6000 and set(malformed) == {*CORRUPTIONS, "bad clock", "stale gap"}
    assert set(refused) == {v for v in CORRUPTIONS.values() if v is not None}
    assert set(liar.lies) == {"nan", "inf", "huge", "shape"}
    assert outcomes["flown"] > 1000 and outcomes["returning"] > 10, outcomes  # the chain ran
    text = "\n".join(said)
    for phrase in ("is not finite", "m/s from zero", "is not 3 numbers", "is not 2 numbers",
                   "frame 'map', expected 'world'", "s is not a time", "repeated",
                   "is older than the last one", "not a unit quaternion", "stale: ",
                   "ahead of the clock", "stamps restarted at", "hover: paused", "clock: stamp",
                   "policy policy-KL-mlp3: output", "policy policy-KL-mlp3: gives shape (1, 5)",
                   "return: geofence: the drone is outside the area", "ok: commands"):  # fmt: skip
        assert phrase in text, phrase
    assert all("\n" not in line for line in said)
    # clean input again: the core flies (after the stamps' guard has followed any restart)
    liar.armed = False
    if core.paused:
        core.pause(False)
    for _ in range(int(2 * core.params.restart_after / DT)):
        t += DT
        clock.t += DT
        for slot in range(slots):
            pos, vel, quat = _truth(world, slot, rng, outside=False)
            _send(core, slot, (t, pos, vel, quat, "world"))
        cmd = core.command(t)
    assert not cmd.hover and cmd.reason == "ok" and core.status == "ok"


def test_a_cause_is_said_once_and_again_at_most_every_report_period(models):
    env = generate("K", 0, 0)
    clock = FakeClock()
    core = ControllerCore(
        env, ModelSet.load(models, fmt="onnx"), CoreParams(report_period=2.0), clock=clock
    )
    lines = []
    for k in range(1000):  # 10 s of the same NaN odometry at 100 Hz
        clock.t = k * 0.01
        core.observe_drone(T0 + k * 0.01, [np.nan, 0.0, 1.0], [0.0, 0.0, 0.0])
        core.observe_person(0, T0 + k * 0.01, [1.0, 0.0], [0.0, 0.0])
        assert core.command(T0 + k * 0.01).hover
        lines += core.pop_reports()
    assert lines == ["refused: drone: position (nan, 0, 1) is not finite"] * 5  # t = 0, 2, ... 8
    for k in range(1000, 1010):  # good odometry: the commands come back, said once
        clock.t = k * 0.01
        core.observe_drone(T0 + k * 0.01, [0.0, -1.5, 2.0], [0.0, 0.0, 0.0])
        core.observe_person(0, T0 + k * 0.01, [1.0, 0.0], [0.0, 0.0])
        assert not core.command(T0 + k * 0.01).hover
        lines += core.pop_reports()
    assert lines[5:] == ["ok: commands from the controller again"]


# ----------------------------------------------------------------------------- timing


def _feed_30hz(core, clock, frames: int) -> float:
    """Good input at 30 Hz for ``frames`` frames (stamps = clock + T0); the last stamp."""
    for k in range(frames):
        clock.t = k * DT
        core.observe_drone(T0 + clock.t, [0.0, -1.5, 2.0], [0.0, 0.0, 0.0])
        core.observe_person(0, T0 + clock.t, [0.0, 0.0], [0.5, 0.0])
        assert not core.command(T0 + clock.t).hover
    return T0 + clock.t


def test_lost_input_hovers_within_100_ms_on_a_fake_clock(models):
    """The watchdog (the node's 100 Hz timer) hovers between max_age and 0.1 s after the last
    message, then once per control period; by the stamps, hover once older than max_age."""
    p = CoreParams()
    assert p.max_age + 0.01 <= 0.1  # the default and the node's 100 Hz watchdog: in time
    clock = FakeClock()
    core = ControllerCore(generate("K", 0, 0), ModelSet.load(models, fmt="onnx"), p, clock=clock)
    last = _feed_30hz(core, clock, 60) - T0
    hovers = []
    for tick in range(1, 101):  # 1 s of watchdog ticks every 10 ms, nothing arrives
        clock.t = last + tick * 0.01
        cmd = core.watchdog()
        if cmd is not None:
            _assert_safe(cmd)
            assert cmd.hover and cmd.reason.startswith("lost: no ")
            hovers.append(clock.t - last)
    assert p.max_age < hovers[0] <= 0.1
    gaps = np.diff(hovers)  # one per control period while it lasts (on the 10 ms ticks)
    assert len(hovers) > 20 and np.all((gaps >= DT) & (gaps <= DT + 0.01 + 1e-9)), gaps
    assert core.pop_reports()[-1].startswith("hover: lost: no ")
    # the stamps' path: the command for a time max_age after the inputs hovers
    assert not core.command(last + T0 + p.max_age - 1e-6).hover
    stale = core.command(last + T0 + p.max_age + 1e-3)
    assert stale.hover and stale.reason == f"stale: drone ({p.max_age + 1e-3:.3f} s)"


def test_pause_hovers_at_once_and_resume_flies_again(models):
    clock = FakeClock()
    core = ControllerCore(generate("K", 0, 0), ModelSet.load(models, fmt="onnx"), clock=clock)
    last = _feed_30hz(core, clock, 30)
    cmd = core.pause(True)
    assert cmd.hover and cmd.reason == "paused" and cmd.stamp == last
    core.observe_drone(last + DT, [0.0, -1.5, 2.0], [1.0, 0.0, 0.0])
    core.observe_person(0, last + DT, [0.0, 0.0], [0.5, 0.0])
    assert core.command(last + DT).hover and core.status == "hover: paused"
    assert core.pause(False) is None
    assert not core.command(last + DT).hover and core.status == "ok"
    assert core.pop_reports()[-2:] == ["hover: paused", "ok: commands from the controller again"]


def test_outside_the_area_the_command_flies_back_in_and_says_so(models):
    bounds = ((-4.0, -4.0, 0.5), (4.0, 4.0, 3.0))
    core = ControllerCore(
        generate("K", 0, 0), ModelSet.load(models, fmt="onnx"), CoreParams(bounds=bounds)
    )
    core.observe_drone(T0, [4.5, 0.0, 0.2], [1.0, 0.0, 0.0])  # beyond x max, below z min
    core.observe_person(0, T0, [0.0, 0.0], [0.0, 0.0])
    cmd = core.command(T0)
    speed = core.params.return_speed
    assert cmd.returning and not cmd.hover
    np.testing.assert_allclose(cmd.velocity, np.array([-1.0, 0.0, 1.0]) * speed / math.sqrt(2))
    np.testing.assert_allclose(cmd.accel, [-LIMITS.a_max, 0.0, LIMITS.a_max])  # braking hard
    assert core.pop_reports() == [
        "return: geofence: the drone is outside the area (z 0.20 m < 0.50 m, x 4.50 m > 4.00 m)"
        f": returning at {speed:g} m/s"
    ]
    core.observe_drone(T0 + DT, [3.0, 0.0, 1.5], [0.0, 0.0, 0.0])
    core.observe_person(0, T0 + DT, [0.0, 0.0], [0.0, 0.0])
    assert not core.command(T0 + DT).returning
    assert core.pop_reports() == ["ok: commands from the controller again"]


def test_the_body_velocity_is_the_setpoint_in_the_drones_yawed_frame(models):
    core = ControllerCore(generate("K", 0, 0), ModelSet.load(models, fmt="onnx"))
    yaw = 0.5 * math.pi  # facing +y: world +x is the body's -y (right)
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    core.observe_drone(T0, [0.0, -1.5, 2.0], [0.3, 0.0, 0.0], q)
    core.observe_person(0, T0, [0.0, 0.0], [0.5, 0.0])
    cmd = core.command(T0)
    vx, vy, vz = cmd.velocity
    np.testing.assert_allclose(cmd.body_velocity, [vy, -vx, vz], atol=1e-12)


# ----------------------------------------------------------------------------- model files


def _props(proto, **changes) -> None:
    """Set (a string) or remove (None) metadata properties of an ONNX model."""
    kept = {p.key: p.value for p in proto.metadata_props}
    for key, value in changes.items():
        kept.pop(key, None) if value is None else kept.__setitem__(key, value)
    del proto.metadata_props[:]
    onnx.helper.set_model_props(proto, kept)


def _weights(proto, name: str, fn) -> None:
    """Replace initializer ``name`` by ``fn(its values)``."""
    for k, init in enumerate(proto.graph.initializer):
        if init.name == name:
            new = numpy_helper.from_array(fn(numpy_helper.to_array(init).copy()), name)
            proto.graph.initializer[k].CopyFrom(new)
            return
    raise KeyError(name)


def _nan_first(w):
    w.flat[0] = np.nan
    return w


def _inf_all(w):
    w[...] = np.inf
    return w


def _five_outputs(proto, names: bool, declared: bool = True) -> None:
    """The last layer widened to 5 outputs (``declared``: the graph's output too; ``names``:
    the targets)."""
    _weights(proto, "W2", lambda w: np.concatenate([w, w[:, :2]], axis=1))
    _weights(proto, "b2", lambda b: np.concatenate([b, b[:2]]))
    if declared:
        proto.graph.output[0].type.tensor_type.shape.dim[1].dim_value = 5
    if names:
        _props(proto, **{"nasfm.target_names": json.dumps(["a", "b", "c", "d", "e"])})


def _float32(proto) -> None:
    """The whole graph in float32 (a valid model, of the wrong dtype)."""
    for name in [i.name for i in proto.graph.initializer]:
        _weights(proto, name, lambda w: w.astype(np.float32))
    for v in (*proto.graph.input, *proto.graph.output):
        v.type.tensor_type.elem_type = onnx.TensorProto.FLOAT


def _extra_input(proto) -> None:
    proto.graph.input.append(
        onnx.helper.make_tensor_value_info("z", onnx.TensorProto.DOUBLE, ["N", 1])
    )


def _policy_edits():
    """(case, edit of the policy's ONNX model, what the one line must say)."""
    missing = [(f"missing {key}", (lambda k: lambda p: _props(p, **{k: None}))(key),
                f"{key}: missing from the model's metadata") for key in PROPS[1:]]  # fmt: skip
    bad = {
        "nasfm.feature_names": ("[x", "not valid JSON (Expecting value: line 1 column 2 (char 1))"),
        "nasfm.metadata": (
            "{",
            "not valid JSON (Expecting property name enclosed in double "
            "quotes: line 1 column 2 (char 1))",
        ),
        "nasfm.target_names": ('"a_x"', "a JSON list is needed"),
        "nasfm.threshold": ("high", "'high' is not a number"),
        "nasfm.format_version": ("2", "'2' is not supported (this nasfm reads version 1)"),
        "nasfm.layout": ("vertical", "'vertical', but stage KL policies take 'full'"),
        "nasfm.stage": ("XX", "unknown policy stage 'XX': one of AB, D, KL, Lab"),
        "nasfm.kind": ("predictor", "a predictor model, not a policy"),
        "nasfm.format": ("nasfm.model", "not a NASFM model export"),
    }
    malformed = [(f"bad {key}", (lambda k, v: lambda p: _props(p, **{k: v}))(key, value),
                  f"{key}: {reason}") for key, (value, reason) in bad.items()]  # fmt: skip
    names = [
        ("names not strings", lambda p: _props(p, **{"nasfm.feature_names": "[1, 2]"}),
         "nasfm.feature_names: not a list of column names"),
        ("metadata a list", lambda p: _props(p, **{"nasfm.metadata": "[]"}),
         "nasfm.metadata: a JSON dict is needed"),
        ("14 feature names", lambda p: _props(p, **{"nasfm.feature_names": json.dumps(
            list(LAYOUTS["full"][:14]))}),
         "graph 'x': shape ['N', 15], but nasfm.feature_names gives 14 columns"),
    ]  # fmt: skip
    graphs = [
        ("NaN weight", lambda p: _weights(p, "W0", _nan_first),
         "weights 'W0': 1 of 270 values are not finite"),
        ("infinite bias", lambda p: _weights(p, "b2", _inf_all),
         "weights 'b2': 3 of 3 values are not finite"),
        ("5 outputs, graph only", lambda p: _five_outputs(p, names=False),
         "graph 'y': shape ['N', 5], but nasfm.target_names gives 3 columns"),
        ("5 outputs, weights only", lambda p: _five_outputs(p, names=False, declared=False),
         "graph 'y': shape ['N', 5], but nasfm.target_names gives 3 columns"),
        ("5 outputs, named", lambda p: _five_outputs(p, names=True),
         "nasfm.target_names: 5 outputs, a policy gives 3"),
        ("float32", _float32, "graph 'x': tensor(float), not float64"),
        ("extra input", _extra_input, "graph inputs: 'x', 'z', not one tensor 'x'"),
    ]  # fmt: skip
    return missing + malformed + names + graphs


def _refusal(folder, fmt: str, **names) -> str:
    with pytest.raises(ValueError) as err:
        ModelSet.load(folder, **names, fmt=fmt)
    line = str(err.value)
    assert "\n" not in line and line == line.strip(), line
    return line


def _copy_set(models, dest, suffix: str):
    dest.mkdir()
    for path in models.glob(f"*{suffix}"):
        shutil.copy(path, dest)
    return dest


def test_every_malformed_onnx_file_is_refused_in_one_line_naming_file_field_and_reason(
    models, tmp_path
):
    good = onnx.load(models / "policy-KL-mlp3.onnx")
    data = (models / "policy-KL-mlp3.onnx").read_bytes()
    cases = _policy_edits()
    for k, (case, edit, reason) in enumerate(cases):
        folder = _copy_set(models, tmp_path / f"edit{k}", ".onnx")
        proto = onnx.ModelProto()
        proto.CopyFrom(good)
        edit(proto)
        bad = folder / "policy-KL-mlp3.onnx"
        bad.write_bytes(proto.SerializeToString())
        assert _refusal(folder, "onnx") == f"{bad}: {reason}", case
    for k, size in enumerate([0, 1, 100, len(data) // 2, len(data) - 1]):  # truncated files
        folder = _copy_set(models, tmp_path / f"cut{k}", ".onnx")
        bad = folder / "policy-KL-mlp3.onnx"
        bad.write_bytes(data[:size])
        line = _refusal(folder, "onnx")
        assert line.startswith(f"{bad}: cannot be read as an ONNX model ("), (size, line)
    # the other kinds: each refused for what it must be
    folder = _copy_set(models, tmp_path / "kinds", ".onnx")
    for stem, prop, value, reason in (
        ("predictor-paths-mlp3", "nasfm.metadata", {"dataset": {"window": 7}},
         "nasfm.metadata: dataset.window 7 is not the model's 10 inputs"),
        ("predictor-paths-mlp3", "nasfm.metadata", {"dataset": {"horizon_frames": 0}},
         "nasfm.metadata: dataset.horizon_frames 0 is not a positive number of frames"),
        ("collision-collision-mlp2", "nasfm.threshold", 1.5,
         "nasfm.threshold: 1.5 is not a probability in (0, 1)"),
        ("collision-collision-mlp2", "nasfm.layout", "full",
         "nasfm.layout: 'full' with 6 inputs, a collision detector takes 'collision' (6)"),
    ):  # fmt: skip
        path = folder / f"{stem}.onnx"
        shutil.copy(models / f"{stem}.onnx", path)
        proto = onnx.load(path)
        _props(proto, **{prop: json.dumps(value) if prop == "nasfm.metadata" else str(value)})
        onnx.save(proto, path)
        assert _refusal(folder, "onnx") == f"{path}: {reason}"
        shutil.copy(models / f"{stem}.onnx", path)
    assert len(cases) >= 25  # (with the 5 truncations and 4 others: 36 files)


def _rewrite_npz(path, **changes) -> None:
    """Rewrite a model file with arrays changed (None: removed; ``metadata``: a dict or text)."""
    arrays = dict(np.load(path))
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        elif key == "metadata":
            arrays[key] = np.array(value if isinstance(value, str) else json.dumps(value))
        else:
            arrays[key] = value
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def test_every_malformed_npz_file_is_refused_in_one_line(models, tmp_path):
    path0 = models / "policy-KL-mlp3.npz"
    meta = json.loads(str(np.load(path0)["metadata"]))
    w = np.load(path0)
    rng = np.random.default_rng(5)
    cases = [
        ("NaN weights", {"param.net.0.weight": np.full((18, 15), np.nan, np.float32)},
         "weights 'net.0.weight' are not finite numbers"),
        ("missing layout", {"metadata": {k: v for k, v in meta.items() if k != "layout"}},
         "missing 'layout'"),
        ("malformed metadata", {"metadata": '{"kind": "policy",'}, "metadata is not valid JSON"),
        ("wrong weight shape", {"param.net.3.weight": np.zeros((23, 17), np.float32)},
         "bad model (Error(s) in loading state_dict for MLP:"),
        ("5 outputs", {"param.net.6.weight": rng.normal(size=(5, 23)).astype(np.float32),
                       "param.net.6.bias": np.zeros(5, np.float32),
                       "std.y_mean": np.zeros(5), "std.y_std": np.ones(5),
                       "metadata": {**meta, "target_names": list("abcde")}},
         "target_names: 5 outputs, a policy gives 3"),
        ("vertical layout", {"metadata": {**meta, "layout": "vertical"}},
         "layout: 'vertical', but stage KL policies take 'full'"),
    ]  # fmt: skip
    assert w["param.net.6.weight"].shape == (3, 23)
    for k, (case, changes, reason) in enumerate(cases):
        folder = _copy_set(models, tmp_path / f"npz{k}", ".npz")
        bad = folder / "policy-KL-mlp3.npz"
        _rewrite_npz(bad, **changes)
        line = _refusal(folder, "npz")
        assert line.startswith(f"{bad}: ") and reason in line, (case, line)
    for k, size in enumerate([0, 200, path0.stat().st_size // 2]):
        folder = _copy_set(models, tmp_path / f"cutnpz{k}", ".npz")
        bad = folder / "policy-KL-mlp3.npz"
        bad.write_bytes(path0.read_bytes()[:size])
        assert _refusal(folder, "npz").startswith(f"{bad}: "), size


def test_export_onnx_writes_nothing_when_one_model_file_is_bad(models, tmp_path):
    """``nasfm export onnx`` from a folder whose last model file is truncated: exit 1, one
    line naming it, and not one file written (all are checked before the first is)."""
    folder = _copy_set(models, tmp_path / "in", ".npz")
    bad = folder / "predictor-paths-mlp3.npz"  # sorted after collision- and policy-
    bad.write_bytes(bad.read_bytes()[:300])
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["export", "onnx", str(folder), "--out", str(out)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: "), result.output
    assert not out.exists() or not any(out.iterdir())
    # a policy the controller could not run (5 outputs) is refused the same way
    bad.write_bytes((models / "predictor-paths-mlp3.npz").read_bytes())
    meta = json.loads(str(np.load(folder / "policy-KL-mlp3.npz")["metadata"]))
    _rewrite_npz(folder / "policy-KL-mlp3.npz", **{
        "param.net.6.weight": np.zeros((5, 23), np.float32), "param.net.6.bias":
        np.zeros(5, np.float32), "std.y_mean": np.zeros(5), "std.y_std": np.ones(5),
        "metadata": {**meta, "target_names": list("abcde")}})  # fmt: skip
    result = CliRunner().invoke(app, ["export", "onnx", str(folder), "--out", str(out)])
    assert result.exit_code == 1 and result.output.strip() == (
        f"error: {folder / 'policy-KL-mlp3.npz'}: target_names: 5 outputs, a policy gives 3"
    )
    assert not out.exists() or not any(out.iterdir())


def test_a_policy_object_of_the_wrong_shape_is_refused_by_the_core(models):
    """The core checks the models it is given (not only those ModelSet.load read)."""
    files = ModelSet.load(models, fmt="onnx")

    class FiveOut:
        def __init__(self, inner):
            self.__dict__["inner"] = inner

        def __getattr__(self, name):
            return getattr(self.__dict__["inner"], name)

        def predict(self, X):
            return np.zeros((np.shape(X)[0], 5))

    with pytest.raises(ValueError, match=r"policy-KL-mlp3\.onnx: outputs: 5 values per input, "
                                         r"a policy gives 3"):  # fmt: skip
        ControllerCore(generate("K", 0, 0), ModelSet(files.folder, FiveOut(files.policy)))


def test_the_command_line_says_what_is_wrong_with_a_model_file(models, tmp_path):
    """Issue 33's messages (``error: nasfm.layout``, ``Expecting value: line 1 column 2``,
    ``operands could not be broadcast together with shapes (3,) (5,)``) now name the file, the
    field and the reason, in one line, exit 1 (``ros bench`` checks before it needs ROS)."""
    env_file = tmp_path / "K.yaml"
    save_env(generate("K", 0, 0), env_file)
    good = onnx.load(models / "policy-KL-mlp3.onnx")
    for k, (edit, reason) in enumerate([
        (lambda p: _props(p, **{"nasfm.layout": None}),
         "nasfm.layout: missing from the model's metadata"),
        (lambda p: _props(p, **{"nasfm.target_names": "[a_x]"}),
         "nasfm.target_names: not valid JSON (Expecting value: line 1 column 2 (char 1))"),
        (lambda p: _five_outputs(p, names=False, declared=False),
         "graph 'y': shape ['N', 5], but nasfm.target_names gives 3 columns"),
    ]):  # fmt: skip
        folder = _copy_set(models, tmp_path / f"cli{k}", "")
        proto = onnx.ModelProto()
        proto.CopyFrom(good)
        edit(proto)
        bad = folder / "policy-KL-mlp3.onnx"
        bad.write_bytes(proto.SerializeToString())
        args = ["ros", "bench", "--models", str(folder), "--env", str(env_file)]
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 1, result.output
        assert result.output.strip().splitlines() == [f"error: {bad}: {reason}"]
