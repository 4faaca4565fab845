"""The run's compile stage (:mod:`nasfm.warmup`): its groups compile what the stages call.

The groups only warm numba's cache, so what is checked is what they must do for that to pay:
after every group has run, flying the stages' kinds of episode (the demonstrations' expert,
the study's presets, a filtered controller on the sensed world, a learned policy's features
and a training epoch) compiles no new kernel signature; each group runs as a task of an
executor and is reported. (The run time it saves is a benchmark's, not a test's.)
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from nasfm.episodes.executor import LocalExecutor
from nasfm.warmup import GROUPS, WAVES, warm_kernels

# In a fresh process (so nothing compiled by other tests counts): every group, then the
# stages' workloads, printing each kernel signature the workloads compiled after the groups.
_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from numba.core.registry import CPUDispatcher
    from nasfm.warmup import GROUPS, warm

    def signatures():
        out = set()
        for name, mod in list(sys.modules.items()):
            if not name.startswith("nasfm"):
                continue
            for attr in vars(mod).values():
                if isinstance(attr, CPUDispatcher):
                    out |= {(attr.py_func.__qualname__, str(s)) for s in attr.signatures}
        return out

    for name in GROUPS:
        warm(name)
    before = signatures()

    from nasfm.control import ASFMController, ExpertController, FollowController
    from nasfm.control.safety import SafetyFilter
    from nasfm.learn.fastmlp import FastMLP
    from nasfm.learn.fused import LOSS_MSE, fit_fused
    from nasfm.learn.models import MLP, Architecture
    from nasfm.learn.train import TrainConfig
    from nasfm.perception.features import feature_vector, obstacle_force
    from nasfm.sim.conditions import PRESETS
    from nasfm.sim.rollout import rollout
    from nasfm.sim.state import from_specs
    from nasfm.world.generate import generate

    specs = [generate(t, 1, seed=5) for t in ("A", "C", "K", "Lab")]
    rollout(specs, ExpertController, max_steps=3)
    for label in ("quadrotor+mocap", "quadrotor+mocap+gusts", "ardrone+onboard"):
        rollout(specs, FollowController, max_steps=3, conditions=PRESETS[label])
    filtered = lambda: SafetyFilter(ASFMController())
    for label in ("ideal", "ardrone+onboard+seen", "quadrotor+mocap+gusts+seen"):
        rollout(specs, filtered, max_steps=3, conditions=PRESETS[label])
    world = from_specs(specs)
    x = feature_vector(world, np.zeros((4, 2)), f_o=obstacle_force(world))
    module = MLP(x.shape[1], 3, Architecture(hidden=(8, 8), activation="relu"))
    X = np.random.default_rng(1).normal(size=(32, x.shape[1])).astype(np.float32)
    Y = X[:, :3].copy()
    config = TrainConfig(epochs=2, batch_size=16)
    fit_fused(module, {"train": (X, Y), "val": (X, Y)}, config, LOSS_MSE)
    FastMLP.from_module(module)(x)  # a few rows: the network's one kernel

    for row in sorted(signatures() - before):
        print("NEW", *row)
    print("DONE")
    """
)


def test_after_the_groups_the_stages_compile_nothing_new():
    proc = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                          timeout=1200)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[-1] == "DONE"
    assert [line for line in lines if line.startswith("NEW")] == []


def test_warm_kernels_runs_each_group_once_in_the_workers():
    logged: list[str] = []
    with LocalExecutor(2, keep_pool=True) as executor:
        seconds = warm_kernels(executor, logged.append)
        assert executor.pools_started == 1
    assert list(seconds) == list(GROUPS) and all(s >= 0.0 for s in seconds.values())
    assert len(logged) == 1 and logged[0].startswith("compile: the kernels, in 2 workers (")
    assert all(name in logged[0] for name in GROUPS)


def test_the_waves_run_every_group_once_the_step_first():
    flat = [name for wave in WAVES for name in wave]
    assert sorted(flat) == sorted(GROUPS) and len(flat) == len(set(flat))
    # the people kernel (the step's group) is compiled before the groups that step the people
    assert "step" in WAVES[0] and {"planners", "flight"}.isdisjoint(WAVES[0])
