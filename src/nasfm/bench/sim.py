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

from ..config import CONTROL_RATE, PeopleParams, SimParams
from ..sim.engine import step
from ..sim.flight import ARDroneFlight, FlightModel, QuadrotorFlight
from ..sim.state import WorldBatch, from_specs
from ..world.generate import generate
from ..world.spec import EnvSpec

__all__ = [
    "PEOPLE_PATHS",
    "bench_people",
    "bench_sim",
    "crowd_beside",
    "mixed_env",
    "steps_per_second",
]

MIXED_TYPES = ("A", "B", "D", "K", "L", "M", "C", "Lab")
_DEFAULT = SimParams()

#: The people's force paths ``bench_people`` times side by side: all pairs without a cut-off
#: (the force before it had one: every pair's exponential, as far apart as 200 m), all pairs
#: within the cut-off, and the default (the cell grid where it pays off).
PEOPLE_PATHS: dict[str, PeopleParams] = {
    "before": PeopleParams(neighbours="all_pairs", force_tolerance=1e-300),
    "all_pairs": PeopleParams(neighbours="all_pairs"),
    "auto": PeopleParams(),
}
#: People per m² of the crowd ``crowd_beside`` adds (its square grows with its head count).
CROWD_DENSITY = 0.05
#: Bot counts of ``bench_people``'s rows.
CROWD_SIZES = (0, 5, 10, 20, 40)


def steps_per_second(
    specs: Sequence[EnvSpec],
    steps: int,
    repeat: int = 3,
    flight: FlightModel | None = None,
    params: SimParams = _DEFAULT,
) -> float:
    """Environment-steps per second of ``step`` on a batch of ``specs`` (best of ``repeat``).

    The drone holds a hover command; environments that end start again from their initial
    state, so no time is spent on finished episodes. ``flight``: the drone's flight model
    (default the ideal point mass, fused into the step); ``params``: the simulator's.
    """
    start = from_specs(list(specs), params=params, flight=flight)
    _timed(start, 1, params, flight)  # compile / warm up
    return max(
        steps * start.batch_size / _timed(start, steps, params, flight) for _ in range(repeat)
    )


def _timed(start: WorldBatch, steps: int, params: SimParams, flight: FlightModel | None) -> float:
    """Seconds of ``steps`` steps from ``start``, the ended environments started again."""
    accel = np.zeros((start.batch_size, 3))
    world = start
    t0 = time.perf_counter()
    for _ in range(steps):
        world = step(world, accel, params, flight=flight)
        if world.done.any():
            world = WorldBatch(world.statics, _restart(world.state, start.state, world.done))
    return time.perf_counter() - t0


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


def crowd_beside(spec: EnvSpec, bots: int, rng: np.random.Generator) -> EnvSpec:
    """``spec`` with ``bots`` bots more, walking between random points of a square beside it.

    The square holds :data:`CROWD_DENSITY` people per m² and starts 10 m past everything in
    the environment along x (so the crowd meets its own obstacles and people only there); the
    bounds are dropped (a room's walls would herd the crowd into it).
    """
    side = (bots / CROWD_DENSITY) ** 0.5
    xs = [spec.companion.position[0], *(g[0] for g in spec.companion.goals)]
    xs += [w.center[0] + 0.5 * (w.size[0] + w.size[1]) for w in spec.walls]
    xs += [t.center[0] + t.radius for t in spec.trunks] + [
        c.center[0] + c.radius for c in spec.canopies
    ]
    xs += [max(b.start[0], b.goal[0]) for b in spec.bots]
    x0, y0 = max(xs) + 10.0, spec.companion.position[1] - 0.5 * side
    u = rng.uniform
    data = spec.model_dump()
    data["bounds"] = None
    data["bots"] = data["bots"] + [
        {"start": [x0 + u(0, side), y0 + u(0, side)], "goal": [x0 + u(0, side), y0 + u(0, side)],
         "speed": u(0.8, 1.4)}
        for _ in range(bots)
    ]  # fmt: skip
    return EnvSpec.model_validate(data)


def bench_people(
    batch: int = 1024,
    sizes: Sequence[int] | None = None,
    steps: int = 20,
    repeat: int = 2,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """The people's forces against the crowd's size: ``batch`` mixed environments, each with a
    crowd of ``n`` bots beside it (:func:`crowd_beside`), stepped under each of
    :data:`PEOPLE_PATHS` in turn (interleaved, best of ``repeat``).

    ``sizes``: the crowds' bot counts (default :data:`CROWD_SIZES`). Returns one row per size:
    ``bots``, ``env_steps_per_s`` (path -> rate) and ``over_before`` (the default path's rate
    over the one without a cut-off).
    """
    say = progress or (lambda msg: None)
    rows = []
    for n in CROWD_SIZES if sizes is None else sizes:
        say(f"people: a crowd of {n} beside each of {batch} mixed environments")
        rng = np.random.default_rng(n)
        specs = [crowd_beside(mixed_env(i), n, rng) for i in range(batch)]
        starts = {
            k: from_specs(specs, params=SimParams(people=pp)) for k, pp in PEOPLE_PATHS.items()
        }
        best = dict.fromkeys(PEOPLE_PATHS, 0.0)
        for k in PEOPLE_PATHS:
            _timed(starts[k], 1, SimParams(people=PEOPLE_PATHS[k]), None)  # compile / warm up
        for _ in range(repeat):
            for k, pp in PEOPLE_PATHS.items():
                rate = steps * batch / _timed(starts[k], steps, SimParams(people=pp), None)
                best[k] = max(best[k], rate)
        rows.append(
            {"bots": n, "env_steps_per_s": best, "over_before": best["auto"] / best["before"]}
        )
    return rows


def mixed_env(i: int) -> EnvSpec:
    """Environment ``i`` of the mixed batch: the types in turn."""
    return generate(MIXED_TYPES[i % len(MIXED_TYPES)], i // len(MIXED_TYPES), 0)


def bench_sim(
    batch: int = 1024,
    steps_alone: int = 3000,
    steps_batched: int = 100,
    progress: Callable[[str], None] | None = None,
    people: bool = True,
) -> dict:
    """Measure the simulator: one C environment alone, a mixed batch, and the cost of contents.

    Returns:
        a dict with ``steps_per_s_alone``, ``env_steps_per_s_batched``, their real-time
        factors, ``batched_over_alone``, ``flight`` (the mixed batch's env-steps/s with each
        of :data:`FLIGHT_MODELS`, and its ratio to the ideal point mass), ``scaling``
        (bots/columns -> env-steps/s) and, with ``people``, ``people``
        (:func:`bench_people` at ``batch``).
    """

    say = progress or (lambda msg: None)
    say("one C environment alone")
    alone = steps_per_second([generate("C", 0, 0)], steps_alone)
    say(f"a batch of {batch} mixed environments")
    mixed = [mixed_env(i) for i in range(batch)]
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
        "people": bench_people(batch, progress=progress) if people else [],
    }
