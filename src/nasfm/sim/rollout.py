"""Closed-loop episodes: a controller flies the drone in a batch of environments."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..config import SimParams
from ..world.spec import EnvSpec
from .engine import step
from .episode import Episode
from .flight import FlightModel
from .state import Outcome, WorldBatch, from_specs

__all__ = ["Controller", "rollout", "rollout_world"]


@runtime_checkable
class Controller(Protocol):
    """Anything that maps the observed world to the drone's acceleration.

    ``reset`` is called once with the initial batch (a privileged planner may
    look at the environments there); ``act`` is called every frame and returns
    ``(B, 3)`` m/s². The world passed in is read-only.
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

    Returns:
        One :class:`Episode` per environment, frames 0 .. its last state.
    """
    B = world.batch_size
    limit = int(world.max_steps.max()) if max_steps is None else int(max_steps)
    P = world.people_pos.shape[1]
    dpos = np.zeros((limit + 1, B, 3))
    dvel = np.zeros((limit + 1, B, 3))
    dacc = np.zeros((limit + 1, B, 3))
    ppos = np.zeros((limit + 1, B, P, 2))
    pvel = np.zeros((limit + 1, B, P, 2))
    contact = np.zeros((limit + 1, B), dtype=np.int8)
    last = np.full(B, limit, dtype=np.int64)
    last[world.done] = 0
    controller.reset(world)
    t = 0
    for t in range(limit):
        dpos[t], dvel[t], ppos[t], pvel[t] = (
            world.drone_pos,
            world.drone_vel,
            world.people_pos,
            world.people_vel,
        )
        contact[t] = world.contact
        if world.done.all():
            break
        accel = np.asarray(controller.act(world), dtype=np.float64)
        running = ~world.done
        world = step(world, np.where(running[:, None], accel, 0.0), params, flight)
        dacc[t] = np.where(running[:, None], world.drone_acc, 0.0)
        ended = running & world.done
        last[ended] = t + 1
        if on_step is not None:
            on_step(t + 1, world)
    else:
        t = limit
    dpos[t], dvel[t], ppos[t], pvel[t] = (
        world.drone_pos,
        world.drone_vel,
        world.people_pos,
        world.people_vel,
    )
    contact[t] = world.contact
    outcome = world.outcome.copy()
    outcome[outcome == Outcome.RUNNING] = Outcome.TIMEOUT if max_steps is None else 0
    episodes = []
    for b in range(B):
        n = int(last[b]) + 1
        mask = world.people_mask[b]
        episodes.append(
            Episode(
                env=specs[b],
                controller=controller.name,
                outcome=Outcome(int(outcome[b])),
                drone_pos=dpos[:n, b].copy(),
                drone_vel=dvel[:n, b].copy(),
                drone_acc=dacc[:n, b].copy(),
                people_pos=ppos[:n, b][:, mask].copy(),
                people_vel=pvel[:n, b][:, mask].copy(),
                contact=contact[:n, b].copy(),
                dt=world.dt,
            )
        )
    return episodes


def rollout(
    specs: Sequence[EnvSpec],
    controller: Controller | Callable[[], Controller],
    max_steps: int | None = None,
    params: SimParams = SimParams(),
    batch_size: int = 256,
    on_step: Callable[[int, WorldBatch], None] | None = None,
    flight: FlightModel | None = None,
) -> list[Episode]:
    """Fly ``controller`` in every environment, ``batch_size`` environments at a time.

    Args:
        specs: the environments.
        controller: a controller, or a factory that makes a fresh one per batch.
        max_steps: stop after this many steps (default: each environment's time limit).
        params: simulator settings.
        batch_size: environments stepped together (bounds the memory of the recording).
        on_step: see :func:`rollout_world`.
        flight: the drone's flight model (default: the ideal point mass of ``params``).
    """
    episodes: list[Episode] = []
    for i in range(0, len(specs), batch_size):
        chunk = list(specs[i : i + batch_size])
        is_instance = isinstance(controller, Controller) and not isinstance(controller, type)
        ctrl = controller if is_instance else controller()
        world = from_specs(chunk, params=params, flight=flight)
        episodes += rollout_world(world, chunk, ctrl, max_steps, params, on_step, flight)
    return episodes
