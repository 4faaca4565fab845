"""The fused batched step against the plain-python reference of one environment.

Random environments (people, bots, yawed walls, trunks, canopies, bounds, waits at goals) are
stepped together in one padded batch; at every step the drone is thrown near a random solid
with a random velocity and command, and every environment's next state must match
``reference_step`` of that environment alone to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from nasfm.config import PeopleParams, SimParams
from nasfm.sim.engine import step
from nasfm.sim.state import WorldBatch, from_specs
from nasfm.world.spec import EnvSpec
from reference_step import Env, EnvState, reference_step

TOL = 1e-9


def _random_spec(rng: np.random.Generator) -> EnvSpec:
    u = rng.uniform
    for _ in range(500):
        n_goals = int(rng.integers(1, 4))
        data = {
            "drone": {"position": [u(-4, 4), u(-4, 4), u(0.5, 3.0)]},
            "companion": {
                "position": [u(-3, 3), u(-3, 3)],
                "goals": [[u(-4, 4), u(-4, 4)] for _ in range(n_goals)],
                "wait": [float(rng.choice([0.0, u(0.05, 0.5)])) for _ in range(n_goals)],
                "speed": u(0.4, 1.3),
            },
            "bots": [
                {"start": [u(-4, 4), u(-4, 4)], "goal": [u(-4, 4), u(-4, 4)], "speed": u(0.4, 1.2)}
                for _ in range(int(rng.integers(0, 5)))
            ],
            "walls": [
                {
                    "center": [u(-5, 5), u(-5, 5), u(0.3, 3.0)],
                    "size": [u(0.2, 2.5), u(0.2, 2.5), u(0.2, 3.0)],
                    "yaw": u(-math.pi, math.pi),
                }
                for _ in range(int(rng.integers(0, 4)))
            ],  # fmt: skip
            "trunks": [
                {"center": [u(-5, 5), u(-5, 5)], "radius": u(0.1, 0.7), "height": u(0.5, 5.0)}
                for _ in range(int(rng.integers(0, 4)))
            ],
            "canopies": [
                {"center": [u(-5, 5), u(-5, 5), u(0.8, 4.5)], "radius": u(0.3, 1.5)}
                for _ in range(int(rng.integers(0, 3)))
            ],
            "time_limit": u(0.3, 2.0),
            "end_on_contact": bool(rng.random() < 0.3),
        }
        if rng.random() < 0.5:
            data["bounds"] = {"min": [-5.5, -5.5, float(rng.choice([0.0, -1.0]))],
                              "max": [5.5, 5.5, u(3.0, 5.0)]}  # fmt: skip
        try:
            return EnvSpec.model_validate(data)
        except ValidationError:
            continue
    raise AssertionError("no valid random environment in 500 draws")


def _env_of(spec: EnvSpec, noise_key: int, params: SimParams) -> Env:
    """The reference's statics, read from the environment file (not from the batch)."""
    comp = spec.companion
    return Env(
        walls=[(np.array(w.center), np.array(w.size) / 2, w.yaw) for w in spec.walls],
        trunks=[(np.array(t.center), t.radius, t.height) for t in spec.trunks],
        canopies=[(np.array(c.center), c.radius) for c in spec.canopies],
        bounds=(np.array(spec.bounds.min), np.array(spec.bounds.max)) if spec.bounds else None,
        goals=[np.array(g) for g in comp.goals],
        waits=list(comp.wait or [0.0] * len(comp.goals)),
        speed=[comp.speed] + [b.speed for b in spec.bots],
        home=[np.array(comp.position)] + [np.array(b.start) for b in spec.bots],
        away=[np.array(comp.goals[0])] + [np.array(b.goal) for b in spec.bots],
        noise_key=int(noise_key),
        max_steps=math.ceil(spec.time_limit / params.dt - 1e-9),
        end_on_contact=spec.end_on_contact,
    )


def _state_of(world: WorldBatch, b: int, n_people: int) -> EnvState:
    def people(a):
        return [a[b, p].copy() for p in range(n_people)]

    return EnvState(
        step=int(world.step[b]), drone_pos=world.drone_pos[b].copy(),
        drone_vel=world.drone_vel[b].copy(), drone_acc=world.drone_acc[b].copy(),
        people_pos=people(world.people_pos), people_vel=people(world.people_vel),
        people_target=people(world.people_target), goal_index=int(world.goal_index[b]),
        wait_left=float(world.wait_left[b]), done=bool(world.done[b]),
        outcome=int(world.outcome[b]), contact=int(world.contact[b]),
        n_contacts=int(world.n_contacts[b]), contact_frames=int(world.contact_frames[b]),
    )  # fmt: skip


def _near_a_solid(env: Env, rng: np.random.Generator) -> np.ndarray:
    """A point within 0.4 m of a random solid's surface (inside or out), or anywhere."""
    solids = env.solids()
    p = np.array([rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(0.1, 4.0)])
    if not solids or rng.random() < 0.15:
        return p
    _, _, nearest = solids[int(rng.integers(len(solids)))]
    q, _ = nearest(p)
    return q + rng.normal(size=3) * 0.2


def _compare(ref: EnvState, world: WorldBatch, b: int, n: int) -> None:
    where = f"env {b}"
    for name in ("drone_pos", "drone_vel", "drone_acc"):
        np.testing.assert_allclose(getattr(world, name)[b], getattr(ref, name), atol=TOL, rtol=0,
                                   err_msg=f"{where} {name}")  # fmt: skip
    for name in ("people_pos", "people_vel", "people_target"):
        np.testing.assert_allclose(getattr(world, name)[b, :n], np.array(getattr(ref, name)),
                                   atol=TOL, rtol=0, err_msg=f"{where} {name}")  # fmt: skip
    assert world.wait_left[b] == pytest.approx(ref.wait_left, abs=TOL), where
    for name in ("step", "goal_index", "done", "outcome", "contact", "n_contacts",
                 "contact_frames"):  # fmt: skip
        assert int(getattr(world, name)[b]) == int(getattr(ref, name)), f"{where} {name}"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fused_step_matches_the_scalar_reference(seed):
    rng = np.random.default_rng(seed)
    params = SimParams(people=PeopleParams(noise=0.3))
    specs = [_random_spec(rng) for _ in range(16)]
    world = from_specs(specs, params=params)
    envs = [_env_of(s, k, params) for s, k in zip(specs, world.noise_key, strict=True)]
    sizes = [1 + len(s.bots) for s in specs]
    touched = 0
    for _ in range(12):
        # throw every drone near a solid, with a random velocity and command
        pos = np.array([_near_a_solid(e, rng) for e in envs])
        world = world.replace(drone_pos=pos, drone_vel=rng.normal(size=(len(specs), 3)) * 1.5)
        accel = rng.normal(size=(len(specs), 3)) * 3.0
        states = [_state_of(world, b, n) for b, n in enumerate(sizes)]
        world = step(world, accel, params)
        for b, (env, st) in enumerate(zip(envs, states, strict=True)):
            _compare(reference_step(env, st, accel[b], params), world, b, sizes[b])
        touched += int(np.count_nonzero(world.contact))
    assert touched > 20  # the drones did touch things: the contact stage was exercised
