"""Throughput of the simulator, measured in this process (``nasfm bench sim``).

Figures are environment-steps per second of :func:`nasfm.sim.engine.step`, and
their ratio to real time (30 steps/s per environment). Nothing here is asserted:
benchmarks report, tests check.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from ..config import CONTROL_RATE
from ..sim.engine import step
from ..sim.flight import ARDroneFlight, FlightModel, QuadrotorFlight
from ..sim.state import WorldBatch, from_specs
from ..world.generate import generate
from ..world.spec import EnvSpec

__all__ = ["bench_sim", "steps_per_second"]

MIXED_TYPES = ("A", "B", "D", "K", "L", "M", "C", "Lab")


def steps_per_second(
    specs: Sequence[EnvSpec], steps: int, repeat: int = 3, flight: FlightModel | None = None
) -> float:
    """Environment-steps per second of ``step`` on a batch of ``specs`` (best of ``repeat``).

    The drone holds a hover command; environments that end start again from their initial
    state, so no time is spent on finished episodes. ``flight``: the drone's flight model
    (default the ideal point mass, fused into the step).
    """
    start = from_specs(list(specs), flight=flight)
    accel = np.zeros((start.batch_size, 3))
    world = step(start, accel, flight=flight)  # compile / warm up
    best = 0.0
    for _ in range(repeat):
        world = start
        t0 = time.perf_counter()
        for _ in range(steps):
            world = step(world, accel, flight=flight)
            if world.done.any():
                world = WorldBatch(world.statics, _restart(world.state, start.state, world.done))
        dt = time.perf_counter() - t0
        best = max(best, steps * start.batch_size / dt)
    return best


def _restart(cur, init, done: np.ndarray):
    """``cur`` (a state dataclass) with the environments of ``done`` set back to ``init``."""
    changes = {}
    for f in dataclasses.fields(cur):
        a, b = getattr(cur, f.name), getattr(init, f.name)
        if dataclasses.is_dataclass(a):
            changes[f.name] = _restart(a, b, done)
        else:
            changes[f.name] = np.where(done.reshape(-1, *([1] * (a.ndim - 1))), b, a)
    return dataclasses.replace(cur, **changes)


#: The flight models ``bench_sim`` also times on the mixed batch (the whole step, sub-steps in).
FLIGHT_MODELS: dict[str, Callable[[], FlightModel]] = {
    "quadrotor": QuadrotorFlight,
    "ardrone": ARDroneFlight,
}


def _with(spec: EnvSpec, bots: int, trunks: int, rng: np.random.Generator) -> EnvSpec:
    """A copy of ``spec`` with ``bots`` bots and ``trunks`` columns scattered far from the path."""
    data = spec.model_dump()
    cx, cy = spec.companion.position
    data["bots"] = [
        {"start": [cx + 30 + 2 * i, cy - 10], "goal": [cx + 30 + 2 * i, cy + 10], "speed": 1.0}
        for i in range(bots)
    ]
    data["trunks"] = [
        {"center": [cx - 30 - 2 * (i % 10), cy - 10 + 2 * (i // 10)], "radius": 0.4, "height": 5}
        for i in range(trunks)
    ]
    data["walls"], data["canopies"] = [], []
    return EnvSpec.model_validate(data)


def bench_sim(
    batch: int = 1024,
    steps_alone: int = 3000,
    steps_batched: int = 100,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Measure the simulator: one C environment alone, a mixed batch, and the cost of contents.

    Returns:
        a dict with ``steps_per_s_alone``, ``env_steps_per_s_batched``, their real-time
        factors, ``batched_over_alone``, ``flight`` (the mixed batch's env-steps/s with each
        of :data:`FLIGHT_MODELS`, and its ratio to the ideal point mass) and ``scaling``
        (bots/columns -> env-steps/s).
    """

    say = progress or (lambda msg: None)
    say("one C environment alone")
    alone = steps_per_second([generate("C", 0, 0)], steps_alone)
    say(f"a batch of {batch} mixed environments")
    mixed = [
        generate(MIXED_TYPES[i % len(MIXED_TYPES)], i // len(MIXED_TYPES), 0) for i in range(batch)
    ]
    batched = steps_per_second(mixed, steps_batched)
    flights = []
    for name, make in FLIGHT_MODELS.items():
        say(f"the mixed batch flown by the {name} model")
        rate = steps_per_second(mixed, steps_batched, flight=make())
        flights.append({"flight": name, "env_steps_per_s": rate, "over_ideal": rate / batched})
    rng = np.random.default_rng(0)
    base = generate("A", 0, 0)
    scaling = []
    for bots, trunks in ((0, 0), (5, 0), (10, 0), (20, 0), (0, 10), (0, 20), (0, 40), (10, 20)):
        say(f"scaling: {bots} bots, {trunks} columns")
        specs = [_with(base, bots, trunks, rng)] * 256
        scaling.append(
            {"bots": bots, "columns": trunks, "env_steps_per_s": steps_per_second(specs, 50, 2)}
        )
    return {
        "steps_per_s_alone": alone,
        "env_steps_per_s_batched": batched,
        "batch": batch,
        "realtime_factor_alone": alone / CONTROL_RATE,
        "realtime_factor_batched": batched / CONTROL_RATE,
        "batched_over_alone": batched / alone,
        "flight": flights,
        "scaling": scaling,
    }
