"""The numba kernels compiled once per run, spread over the workers, before the stages need them.

A fresh clone's first run spends most of its time compiling: each kernel is compiled where it
is first called, and numba's on-disk cache (``cache=True``) is only read by a process that
calls a kernel *after* another has written it. The stage runner's workers start their pieces
together, so each worker compiled every kernel its pieces call, the other worker compiling the
same ones at the same time (measured on a cold ``nasfm reproduce --quick``, per worker, CPU
seconds: the demonstrations' two workers 75 and 74 s, the same kernels; the kept pool's two
workers 155 and 157 s, the same seventeen kernels).

:func:`warm_kernels` runs the groups of :data:`GROUPS` as tasks of the run's executor before
the first stage, in the waves of :data:`WAVES`, the longest first: each group compiles (or,
once cached, loads) a set of kernels on a tiny workload through the code paths the stages use,
no two groups of a wave the same kernel, so each kernel is compiled once, in one worker, and
every later caller loads it from the cache (the people kernel, which every step runs, is the
first wave's, so that the second wave's planners and flight models load it). A group only
warms: it returns nothing the stages read, and a kernel it misses (another signature) is
compiled where it is first called, as before. Results are the same with or without it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .bench.sim import mixed_env
from .control import ASFMController, ExpertController, FollowController
from .control.safety import SafetyFilter
from .learn.fastmlp import FastMLP
from .learn.fused import LOSS_BCE, LOSS_MSE, fit_fused
from .learn.models import MLP, Architecture
from .learn.train import TrainConfig
from .perception.features import feature_vector
from .sim.conditions import PRESETS
from .sim.engine import step
from .sim.onboard import Onboard
from .sim.rollout import rollout
from .sim.state import from_specs
from .world.generate import generate

__all__ = ["GROUPS", "WAVES", "warm", "warm_kernels"]


def _world():
    return from_specs([mixed_env(i) for i in range(2)])


def _flight() -> None:
    """The quadrotor's and the AR.Drone's steps: the people kernel, the fused flight kernels,
    the gusts, the sensing noise (rollouts of two steps under two study presets)."""
    spec = [generate("C", 0, seed=3)]
    for label in ("quadrotor+mocap+gusts", "ardrone+onboard"):
        rollout(spec, FollowController, max_steps=2, conditions=PRESETS[label])


def _sensing() -> None:
    """The range sensor, the local memory, the people detector and the tracker (the sensed
    world of ``ardrone+onboard+seen``, on a world that is not stepped)."""
    world = _world()
    Onboard(PRESETS["ardrone+onboard+seen"].sensing, world.batch_size).sense(world, world)


def _step() -> None:
    """The step under the ideal point mass: the people kernel (the people phase, inlined: the
    largest compile, shared by every flight model's step) and the ideal flight's kernel."""
    world = _world()
    step(world, np.zeros((world.batch_size, 3)))


def _planners() -> None:
    """The expert's planner and ASFM's forces and online path predictor (their resets roll
    the people forward by the step: loaded from the cache the first wave wrote)."""
    world = _world()
    for controller in (ExpertController(), ASFMController()):
        controller.reset(world)
        controller.act(world)


def _learning() -> None:
    """The braking filter's constraints, the people's feature kernel, the numpy network and
    the fused trainer (the obstacle feature and the online predictor are the planners' group's:
    ASFM runs them)."""
    world = _world()
    brake = SafetyFilter(FollowController())
    brake.reset(world)
    brake.act(world)
    x = feature_vector(world, np.zeros((world.batch_size, 2)), f_o=np.zeros((world.batch_size, 3)))
    rng = np.random.default_rng(0)
    X = rng.normal(size=(16, x.shape[1])).astype(np.float32)
    Y = rng.normal(size=(16, 1)).astype(np.float32)
    config = TrainConfig(epochs=1, batch_size=8, early_stopping=False)
    for loss, target in ((LOSS_MSE, Y), (LOSS_BCE, (Y > 0).astype(np.float32))):
        module = MLP(X.shape[1], 1, Architecture(hidden=(4,), activation="tanh"))
        fit_fused(module, {"train": (X, target), "val": (X, target)}, config, loss)
    FastMLP.from_module(module)(X[:1].astype(np.float64))


#: Group name -> its workload; no two groups of one wave compile the same kernel.
GROUPS: dict[str, Callable[[], None]] = {
    "step": _step,
    "sensing": _sensing,
    "learning": _learning,
    "planners": _planners,
    "flight": _flight,
}

#: The groups in waves, each wave's groups side by side in the workers, the longest first: the
#: second wave's planners and flight models step the people, whose kernel the first wave's
#: ``step`` compiled (cold compile, s, in a 2-worker compile stage on a busy host: step 55–61,
#: sensing 37–45, learning 36–40; flight 31–41, planners 28–35).
WAVES: tuple[tuple[str, ...], ...] = (("step", "sensing", "learning"), ("flight", "planners"))


def warm(name: str) -> float:
    """Run group ``name``'s workload in this process; its wall seconds (a task: picklable)."""
    t0 = time.perf_counter()
    GROUPS[name]()
    return time.perf_counter() - t0


def warm_kernels(executor, log: Callable[[str], None] | None = None,
                 progress: bool = True) -> dict[str, float]:  # fmt: skip
    """Every group of :data:`GROUPS` as a task of ``executor`` (its workers keep what they
    compiled or loaded), wave by wave (:data:`WAVES`), with a progress bar on stderr
    (``progress``); group name -> its seconds in its worker."""
    done: dict[str, float] = {}
    columns = (TextColumn("[bold]compiling the kernels"), BarColumn(), MofNCompleteColumn(),
               TextColumn("groups"), TimeElapsedColumn())  # fmt: skip
    with Progress(*columns, console=Console(stderr=True), transient=True,
                  disable=not progress) as bar:  # fmt: skip
        task = bar.add_task("compile", total=len(GROUPS))
        for wave in WAVES:
            for c in executor.map(warm, list(wave)):
                done[c.task] = c.result
                bar.advance(task)
    seconds = {n: done[n] for n in GROUPS}
    if log is not None:
        shown = ", ".join(f"{n} {seconds[n]:.0f} s" for n in GROUPS)
        log(f"compile: the kernels, in {executor.workers} workers ({shown})")
    return seconds
