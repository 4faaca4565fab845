"""Cost of on-board sensing, measured in this process (``nasfm bench range``).

Figures: rays per second of one range-sensor scan over a batch of mixed environments (with
its noise and without), and environment-steps per second of the simulator's step alone, with
the range sensor at its rate, with the range sensor, the people detector and the tracker, and
with the whole sensed world (``--sensing ...+seen``: the sensors, the local memory and the
tracks laid out as the world the controller sees, :class:`~nasfm.sim.onboard.Onboard`) — bare
(``engine.step``) and in closed loop under the ASFM controller (which then plans on the sensed
world). Nothing here is asserted: benchmarks report, tests check.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numba
import numpy as np

from .._threads import threads_for
from ..control import make_controller
from ..sim.engine import step
from ..sim.onboard import Onboard
from ..sim.people_detector import DetectorParams, detect
from ..sim.range_sensor import RangeSensorParams, scan, scan_due, update_scan, yaw_rotation
from ..sim.sensing import SensingParams
from ..sim.state import WorldBatch, from_specs
from ..sim.tracker import TrackerParams, track_step, tracker_initial
from ..world.generate import generate
from .sim import MIXED_TYPES

__all__ = ["bench_range", "rays_per_second"]


def _mixed(batch: int) -> WorldBatch:
    specs = [generate(MIXED_TYPES[i % len(MIXED_TYPES)], i // len(MIXED_TYPES), 0)
             for i in range(batch)]  # fmt: skip
    return from_specs(specs)


def rays_per_second(params: RangeSensorParams, world: WorldBatch, repeat: int = 5) -> float:
    """Rays per second of :func:`~nasfm.sim.range_sensor.scan` over ``world`` (best of repeat)."""
    rot = yaw_rotation(np.zeros(world.batch_size))
    args = (params, world.solids, world.drone_pos, rot, world.noise_key, world.step)
    scan(*args)  # compile / warm up
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        scan(*args)
        best = min(best, time.perf_counter() - t0)
    return world.batch_size * params.ray_count / best


class _Sensing:
    """The on-board sensing of one closed loop: the range sensor, and the people if asked."""

    def __init__(self, sensor: RangeSensorParams, people: bool) -> None:
        self.sensor, self.people = sensor, people
        self.detector, self.tracker = DetectorParams(), TrackerParams()
        self.scan = self.tracks = self.frame = None

    def reset(self) -> None:
        self.scan = self.tracks = self.frame = None

    def __call__(self, world: WorldBatch) -> None:
        rot = yaw_rotation(np.zeros(world.batch_size))
        self.scan = update_scan(self.sensor, self.scan, world.solids, world.drone_pos, rot,
                                world.noise_key, world.step, world.dt)  # fmt: skip
        if not self.people:
            return
        if self.tracks is None:
            self.tracks = tracker_initial(self.tracker, world.batch_size)
        fresh = scan_due(self.detector, world.step, world.dt)
        if fresh.any() or self.frame is None:  # a detector frame is taken only when due
            self.frame = detect(self.detector, world.solids, world.drone_pos, rot,
                                world.people_pos, world.people_mask, world.noise_key,
                                world.step)  # fmt: skip
        self.tracks = track_step(self.tracker, self.tracks, self.frame, world.dt, fresh)


class _Sensed:
    """The sensed world of one closed loop (:class:`~nasfm.sim.onboard.Onboard`, exact state):
    what the controller is shown."""

    def __init__(self, sensor: RangeSensorParams) -> None:
        self.sensing = SensingParams(obstacles="range", people="camera", people_frame="drone",
                                     range_sensor=sensor)  # fmt: skip
        self.onboard: Onboard | None = None

    def reset(self) -> None:
        self.onboard = None

    def __call__(self, world: WorldBatch) -> WorldBatch:
        if self.onboard is None:
            self.onboard = Onboard(self.sensing, world.batch_size)
        return self.onboard.sense(world, world)


def _loop_seconds(
    world: WorldBatch, steps: int, sensing: _Sensing | _Sensed | None, controller: str | None
) -> float:
    """Seconds of ``steps`` steps from ``world`` (the drone hovers without a controller); the
    controller acts on the sensed world where ``sensing`` makes one."""
    ctrl = make_controller(controller) if controller else None
    hover = np.zeros((world.batch_size, 3))
    if sensing is not None:
        sensing.reset()
    w = world
    if ctrl is not None:
        ctrl.reset(w)
    t0 = time.perf_counter()
    for _ in range(steps):
        shown = sensing(w) if sensing is not None else None
        shown = w if shown is None else shown
        w = step(w, ctrl.act(shown) if ctrl is not None else hover)
    return time.perf_counter() - t0


def bench_range(
    batch: int = 1024,
    steps: int = 90,
    repeat: int = 3,
    sensor: RangeSensorParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Measure the range sensor's rays/s and the step's cost with on-board sensing.

    Returns:
        a dict with ``rays_per_s`` (default sensor, noise included), ``rays_per_s_exact`` (no
        noise), ``sensor`` (its parameters), ``steps`` (rows of env-steps/s per setting, bare
        and under ASFM, with their ratio to the same loop without sensing), ``threads``.
    """
    say = progress or (lambda msg: None)
    sensor = sensor or RangeSensorParams()
    say(f"a batch of {batch} mixed environments")
    world = _mixed(batch)
    threads_for(batch)
    say("range sensor: rays per second")
    rays = rays_per_second(sensor, world)
    exact = rays_per_second(sensor.model_copy(update={"range_sigma": 0.0,
                                                      "range_sigma_rel": 0.0, "dropout": 0.0}),
                            world)  # fmt: skip
    settings = []
    for controller in (None, "asfm"):
        settings.append((controller, "no sensing", None))
        settings.append((controller, "range sensor", _Sensing(sensor, people=False)))
        settings.append((controller, "range sensor + people", _Sensing(sensor, people=True)))
        settings.append((controller, "sensed world", _Sensed(sensor)))
    best = [np.inf] * len(settings)
    for rep in range(repeat + 1):  # interleaved, so a change of the machine's load hits all alike
        say(f"closed loops, pass {rep + 1} of {repeat + 1} (the first warms up)")
        for i, (controller, _, sensing) in enumerate(settings):
            seconds = _loop_seconds(world, steps, sensing, controller)
            if rep:
                best[i] = min(best[i], seconds)
    rows = []
    for i, (controller, name, _) in enumerate(settings):
        base = best[i - i % 4]  # the same loop without sensing
        rows.append({"loop": controller or "step", "sensing": name,
                     "env_steps_per_s": steps * batch / best[i],
                     "over_no_sensing": base / best[i]})  # fmt: skip
    return {
        "batch": batch,
        "rays_per_s": rays,
        "rays_per_s_exact": exact,
        "sensor": sensor.model_dump(),
        "rays_per_scan": sensor.ray_count,
        "steps": rows,
        "threads": numba.get_num_threads(),
    }
