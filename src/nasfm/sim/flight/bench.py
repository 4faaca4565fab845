"""Speed of the flight models: batched env-steps per second of 30 Hz control.

One env-step is one drone flown through one 1/30 s control step, sub-steps
included (the quadrotor's 8 at 240 Hz). For the ratio, RotorPy's own speed on
the same machine: its batched torch vehicle ``BatchedMultirotor`` (cmd_acc,
fixed-step RK4 at the same 240 Hz) when installed with its ``batched`` extra,
and its single ``Multirotor`` (scipy RK45), both optional.

Run: ``python -m nasfm.sim.flight.bench [--seconds S] [--threads N]``. Prints figures; it
asserts nothing about timings.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from ..._threads import limit, threads_for
from ...config import SimParams
from .ardrone import ARDroneFlight
from .base import FlightModel
from .quadrotor import QuadrotorFlight
from .vehicles import CRAZYFLIE

__all__ = ["bench_model", "bench_rotorpy", "main"]

DT = SimParams().dt  # s, the control step
GRAVITY = np.array([0.0, 0.0, 9.81])


def _rate(run: Callable[[], None], items: int, seconds: float) -> tuple[float, float]:
    """Items per wall second and per CPU second of ``run`` (warmed up, run ~``seconds``).

    The CPU figure (process time of all threads) is what one whole core does; on a
    machine shared with other work it is the less disturbed of the two.
    """
    run()
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        run()
        n += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return items * n / elapsed, items * n / max(time.process_time() - c0, 1e-9)


def bench_model(model: FlightModel, batch: int, seconds: float = 2.0) -> tuple[float, float]:
    """Env-steps per wall second and per CPU second of ``model``, ``batch`` drones, 30 Hz.

    Args:
        model: the flight model.
        batch: number of drones flown together.
        seconds: how long to measure, s.
    """
    rng = np.random.default_rng(0)
    state = [model.initial(rng.normal(size=(batch, 3)) + [0, 0, 2], np.zeros((batch, 3)))]
    cmd = rng.uniform(-2, 2, size=(batch, 3))
    active = np.ones(batch, bool)

    def run():
        state[0] = model.integrate(state[0], cmd, DT, active)

    return _rate(run, batch, seconds)


def bench_rotorpy(batch: int, seconds: float = 2.0) -> tuple[str, tuple[float, float]] | None:
    """RotorPy's env-steps per second at 30 Hz control with 240 Hz steps (None: not installed).

    Args:
        batch: drones; 1 uses the single ``Multirotor`` (scipy RK45), more the batched
            torch ``BatchedMultirotor`` (RK4) when present.
        seconds: how long to measure, s.

    Returns:
        ``(what was measured, (env-steps per wall second, per CPU second))``.
    """
    try:  # optional dependency: rotorpy (dev extra)
        from rotorpy.vehicles import multirotor as rp
        from rotorpy.vehicles.crazyflie_params import quad_params
    except ImportError:
        return None
    n_sub = QuadrotorFlight().substeps(DT)
    hover = CRAZYFLIE.hover_rotor_speed
    if batch == 1:
        s0 = {
            "x": np.zeros(3),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(4, hover),
        }
        vehicle = rp.Multirotor(quad_params, initial_state=s0, control_abstraction="cmd_acc")
        state = [dict(s0)]
        control = {"cmd_acc": np.array([0.5, -0.3, 0.2]) + GRAVITY}

        def run():
            for _ in range(n_sub):
                state[0] = vehicle.step(state[0], control, DT / n_sub)

        return "Multirotor (scipy RK45), 1 drone", _rate(run, 1, seconds)
    if not hasattr(rp, "BatchedMultirotor"):
        return None
    try:  # optional dependencies: torch, torchdiffeq, roma (rotorpy[batched])
        import torch
    except ImportError:
        return None
    dev = torch.device("cpu")
    params = rp.BatchedMultirotorParams([quad_params] * batch, batch, dev)
    s0 = {
        "x": torch.zeros(batch, 3, dtype=torch.double),
        "v": torch.zeros(batch, 3, dtype=torch.double),
        "q": torch.tensor([[0.0, 0.0, 0.0, 1.0]] * batch, dtype=torch.double),
        "w": torch.zeros(batch, 3, dtype=torch.double),
        "wind": torch.zeros(batch, 3, dtype=torch.double),
        "rotor_speeds": torch.full((batch, 4), hover, dtype=torch.double),
    }
    vehicle = rp.BatchedMultirotor(
        params, batch, s0, dev, control_abstraction="cmd_acc", integrator="rk4"
    )
    state = [{k: v.clone() for k, v in s0.items()}]
    cmd = torch.tensor(np.random.default_rng(0).uniform(-2, 2, (batch, 3)) + GRAVITY)
    control = {"cmd_acc": cmd}
    idxs = list(range(batch))

    def run():
        with torch.no_grad():
            for _ in range(n_sub):
                state[0] = vehicle.step(state[0], control, DT / n_sub, idxs)

    return f"BatchedMultirotor (torch RK4, {torch.get_num_threads()} threads)", _rate(
        run, batch, seconds
    )


def main(argv: list[str] | None = None) -> None:
    """Print env-steps/s of the flight models and of RotorPy for 1 and 1,024 drones."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="measuring time per figure, s")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 1024])
    ap.add_argument("--no-rotorpy", action="store_true", help="skip RotorPy")
    ap.add_argument("--threads", type=int, default=None, help="cap on numba threads")
    args = ap.parse_args(argv)
    if args.threads is not None:
        limit(args.threads)
    threads_for(max(args.batches))
    models = {
        "quadrotor (midpoint, 240 Hz)": QuadrotorFlight(),
        "quadrotor (rk4, 240 Hz)": QuadrotorFlight(integrator="rk4"),
        "ardrone (240 Hz)": ARDroneFlight(),
    }
    ours = {}
    for batch in args.batches:
        for name, model in models.items():
            wall, cpu = bench_model(model, batch, args.seconds)
            ours[name, batch] = wall
            print(f"{name:34s} B={batch:5d}: {wall:12,.0f} env-steps/s  ({cpu:,.0f} per CPU-s)")
        if not args.no_rotorpy:
            got = bench_rotorpy(batch, args.seconds)
            if got is None:
                print(f"{'rotorpy':34s} B={batch:5d}: not installed")
                continue
            what, (wall, cpu) = got
            ratio = ours["quadrotor (midpoint, 240 Hz)", batch] / wall
            print(f"rotorpy {what}")
            print(f"{'':34s} B={batch:5d}: {wall:12,.2f} env-steps/s  ({cpu:,.2f} per CPU-s;"
                  f" quadrotor is {ratio:,.0f}x faster)")  # fmt: skip


if __name__ == "__main__":
    main()
