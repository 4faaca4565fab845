"""Closed-loop episodes: a controller flies the drone in a batch of environments."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..config import SimParams
from ..world.spec import EnvSpec
from .conditions import IDEAL, Conditions, Disturbances
from .engine import step
from .episode import Episode
from .flight import FlightModel, IdealFlight
from .sensed_record import SensedTape
from .state import Outcome, WorldBatch, from_specs

__all__ = ["PLAN_WITH", "Controller", "Tape", "rollout", "rollout_world"]

#: What controllers are told of the vehicle they fly, for the cache keys of results flown under
#: realistic flight (1: nothing; 2: the expert plans through the flight model's planner and
#: the safety filter brakes ahead of its response time, ``plan_with``; 3: the same, the
#: AR.Drone's plans flown at :data:`~nasfm.sim.flight.ardrone.PLAN_RATE_ARDRONE`).
PLAN_WITH = 3


@runtime_checkable
class Controller(Protocol):
    """Anything that maps the observed world to the drone's acceleration.

    ``reset`` is called once with the initial batch (a privileged planner may
    look at the environments there); ``act`` is called every frame and returns
    ``(B, 3)`` m/s². The world passed in is read-only.

    Optional: a controller that plans through a model of the drone (the expert) or brakes
    ahead of its lag (the safety filter) has ``plan_with(model)``; the rollout calls it
    before ``reset`` with the flight model it flies, so that it knows the drone it commands.
    """

    name: str

    def reset(self, world: WorldBatch) -> None: ...

    def act(self, world: WorldBatch) -> np.ndarray: ...


def rollout_world(
    world: WorldBatch,
    specs: Sequence[EnvSpec],
    controller: Controller,
    max_steps: int | None = None,
    params: SimParams = SimParams(),
    on_step: Callable[[int, WorldBatch], None] | None = None,
    flight: FlightModel | None = None,
    conditions: Conditions = IDEAL,
) -> list[Episode]:
    """Run ``controller`` from ``world`` until every environment is done (or ``max_steps``).

    Args:
        world: the initial batch (from :func:`~nasfm.sim.state.from_specs` with ``params``
            and ``flight``).
        specs: the environment of each batch entry (stored in the episodes).
        controller: the drone's controller.
        max_steps: stop after this many steps (default: each environment's time limit).
        params: simulator settings.
        on_step: called after every step with (steps done, world), e.g. for a progress bar.
        flight: the drone's flight model (default: the ideal point mass of ``params``).
        conditions: what the controller sees and the wind (the flight model is ``flight``,
            built from ``conditions.flight`` by :func:`rollout`). The controller acts on
            the world as sensed; the episode records the truth.

    Returns:
        One :class:`Episode` per environment, frames 0 .. its last state.
    """
    B = world.batch_size
    senses = Disturbances(conditions, world)
    limit = int(world.max_steps.max()) if max_steps is None else int(max_steps)
    tape = Tape(limit + 1, B, world.people_pos.shape[1])
    if senses.onboard is not None:  # sensed on board: the episodes record what was sensed
        tape.sensed = SensedTape(limit + 1, B)
    last = np.full(B, limit, dtype=np.int64)
    last[world.done] = 0
    plan_with = getattr(controller, "plan_with", None)  # a planner learns what it flies
    if plan_with is not None:
        plan_with(flight if flight is not None else IdealFlight.of(params))
    controller.reset(world)
    t = 0
    for t in range(limit):
        tape.record(t, world)
        if world.done.all():
            break
        seen = senses.seen(world)
        if tape.sensed is not None:
            tape.sensed.record(t, seen, senses.onboard)
        accel = np.asarray(controller.act(seen), dtype=np.float64)
        running = ~world.done
        braking = getattr(controller, "braking", None)  # a safety filter's raise, if any
        if braking is not None:
            tape.braking[t] = np.where(running, braking, 0.0)
            tape.braked = True
        command = senses.command(np.where(running[:, None], accel, 0.0))
        world = step(world, command, params, flight, senses.air(world))
        tape.acc[t] = np.where(running[:, None], world.drone_acc, 0.0)
        last[running & world.done] = t + 1
        if on_step is not None:
            on_step(t + 1, world)
    else:
        t = limit
    tape.record(t, world)
    outcome = world.outcome.copy()
    outcome[outcome == Outcome.RUNNING] = Outcome.TIMEOUT if max_steps is None else 0
    return [
        tape.episode(
            b,
            int(last[b]) + 1,
            world.people_mask[b],
            specs[b],
            controller.name,
            Outcome(int(outcome[b])),
            world.dt,
        )  # fmt: skip
        for b in range(B)
    ]


class Tape:
    """Frame-by-frame buffers of a batched rollout: ``(frames, B, ...)``."""

    def __init__(self, frames: int, B: int, P: int) -> None:
        self.pos = np.zeros((frames, B, 3))
        self.vel = np.zeros((frames, B, 3))
        self.acc = np.zeros((frames, B, 3))
        self.ppos = np.zeros((frames, B, P, 2))
        self.pvel = np.zeros((frames, B, P, 2))
        self.contact = np.zeros((frames, B), dtype=np.int8)
        self.braking = np.zeros((frames, B))
        self.braked = False  # the controller reported a safety filter's braking
        self.sensed: SensedTape | None = None  # what was sensed on board (``+seen``), if any

    def record(self, t: int, world: WorldBatch) -> None:
        """Store frame ``t`` (the command of frame t is stored by the caller, once known)."""
        self.pos[t], self.vel[t] = world.drone_pos, world.drone_vel
        self.ppos[t], self.pvel[t] = world.people_pos, world.people_vel
        self.contact[t] = world.contact

    def episode(self, b, n, mask, spec, name, outcome, dt) -> Episode:
        """Environment ``b``'s first ``n`` frames as an episode (padded people dropped)."""
        return Episode(
            env=spec,
            controller=name,
            outcome=outcome,
            drone_pos=self.pos[:n, b].copy(),
            drone_vel=self.vel[:n, b].copy(),
            drone_acc=self.acc[:n, b].copy(),
            people_pos=self.ppos[:n, b][:, mask].copy(),
            people_vel=self.pvel[:n, b][:, mask].copy(),
            contact=self.contact[:n, b].copy(),
            dt=dt,
            braking=self.braking[:n, b].copy() if self.braked else None,
            sensed=None if self.sensed is None else self.sensed.layer(b, n),
        )


def rollout(
    specs: Sequence[EnvSpec],
    controller: Controller | Callable[[], Controller],
    max_steps: int | None = None,
    params: SimParams = SimParams(),
    batch_size: int = 256,
    on_step: Callable[[int, WorldBatch], None] | None = None,
    flight: FlightModel | None = None,
    conditions: Conditions = IDEAL,
) -> list[Episode]:
    """Fly ``controller`` in every environment, ``batch_size`` environments at a time.

    Args:
        specs: the environments.
        controller: a controller, or a factory that makes a fresh one per batch.
        max_steps: stop after this many steps (default: each environment's time limit).
        params: simulator settings.
        batch_size: environments stepped together (bounds the memory of the recording).
        on_step: see :func:`rollout_world`.
        flight: the drone's flight model (default: the one ``conditions`` names).
        conditions: flight model, sensing and wind (default: the ideal point mass, exact
            state, still air — the thesis's simulator).

    Raises:
        ValueError: ``flight`` given with ``conditions`` naming another flight model.
    """
    if flight is None:
        flight = conditions.flight_model()
    elif conditions.flight not in ("ideal", flight.name):
        raise ValueError(f"flight {flight.name!r} given with conditions of {conditions.flight!r}")
    episodes: list[Episode] = []
    for i in range(0, len(specs), batch_size):
        chunk = list(specs[i : i + batch_size])
        is_instance = isinstance(controller, Controller) and not isinstance(controller, type)
        ctrl = controller if is_instance else controller()
        world = from_specs(chunk, params=params, flight=flight)
        episodes += rollout_world(
            world, chunk, ctrl, max_steps, params, on_step, flight, conditions
        )
    return episodes
