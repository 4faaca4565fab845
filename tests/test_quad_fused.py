"""The sub-stepped flight models' fused step against the phased path, the reference.

Under the quadrotor and the AR.Drone the step runs the people kernel, then one kernel that
flies, resolves contacts and keeps the books (:mod:`nasfm.sim.fused_flight`);
:func:`nasfm.sim.engine.step_phased` runs the phases as separate kernels, as every model did
before. Episodes under the ``quadrotor``, ``quadrotor+mocap+gusts`` and ``ardrone`` conditions
(a mixed batch of every type, a controller that chases the companion with a wobble, so the
drone meets people, solids and the floor) and a batch whose environments end at different
steps must be equal bit for bit, every field of the flight state and the books included.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nasfm.bench.sim import mixed_env
from nasfm.sim import engine, rollout
from nasfm.sim.conditions import PRESETS, Conditions
from nasfm.sim.flight import ARDroneFlight, QuadrotorFlight
from nasfm.sim.fused_flight import fuses
from nasfm.sim.state import from_specs

CONDITIONS = {
    "quadrotor": Conditions(flight="quadrotor"),
    "quadrotor+mocap+gusts": PRESETS["quadrotor+mocap+gusts"],
    "ardrone": Conditions(flight="ardrone"),
}
ENVS = 16
STEPS = 60
FIELDS = ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact")


class Chaser:
    """Toward the companion (at 1.2 m, or at the floor every third environment), with a wobble
    of its own per environment and frame."""

    name = "chaser"

    def reset(self, world) -> None:
        self.t = 0

    def act(self, world) -> np.ndarray:
        self.t += 1
        B = world.batch_size
        z = np.where(np.arange(B) % 3 == 2, 0.0, 1.2)[:, None]
        head = np.concatenate([world.people_pos[:, 0], z], axis=1)
        phase = np.arange(B)[:, None] * 0.7 + np.array([0.0, 2.1, 4.2]) + 0.13 * self.t
        return 4.0 * (head - world.drone_pos) - 1.0 * world.drone_vel + 3.0 * np.sin(phase)


def _fly(name: str) -> list:
    specs = [mixed_env(i) for i in range(ENVS)]
    return rollout.rollout(specs, Chaser(), max_steps=STEPS, conditions=CONDITIONS[name])


@pytest.mark.parametrize("name", list(CONDITIONS))
def test_episodes_equal_the_phased_path_frame_for_frame(name, monkeypatch):
    fused = _fly(name)
    monkeypatch.setattr(rollout, "step", engine.step_phased)
    phased = _fly(name)
    touched = 0
    for a, b in zip(fused, phased, strict=True):
        assert a.frames == b.frames == STEPS + 1
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"{name}: {f}")
        touched += int(a.contact.any())
    assert touched >= 4  # the drone met something: the contact phase ran in earnest


def _arrays(world) -> dict[str, np.ndarray]:
    s = world.state
    out = {f.name: getattr(s, f.name) for f in dataclasses.fields(s) if f.name != "drone"}
    out |= {f"drone.{f.name}": getattr(s.drone, f.name) for f in dataclasses.fields(s.drone)}
    return out


@pytest.mark.parametrize("flight", [QuadrotorFlight(), ARDroneFlight()])
def test_batch_ending_at_different_steps_equals_the_phased_path(flight):
    """Forty environments: a block of 32 lanes and a partial one (the quadrotor's SIMD)."""
    assert fuses(flight) and not fuses(QuadrotorFlight(integrator="rk4"))
    specs = [mixed_env(i).model_copy(update={"time_limit": 0.2 + 0.1 * (i % 5)})
             for i in range(40)]  # fmt: skip
    fused = phased = from_specs(specs, flight=flight)
    rng = np.random.default_rng(5)
    for _ in range(25):
        accel = rng.normal(scale=4.0, size=(len(specs), 3))
        wind = rng.normal(scale=2.0, size=(len(specs), 3))
        fused = engine.step(fused, accel, flight=flight, wind=wind)
        phased = engine.step_phased(phased, accel, flight=flight, wind=wind)
        a, b = _arrays(fused), _arrays(phased)
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert fused.done.all() and len(set(fused.state.step.tolist())) == 5
