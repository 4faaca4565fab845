"""Domain randomisation: conditions whose vehicle and command latency are drawn at random.

A controller that will fly a real vehicle, whose parameters nobody knows exactly, is trained
on many simulated ones instead of one (dynamics randomisation: Peng et al. 2018, "Sim-to-real
transfer of robotic control with dynamics randomization"; Tobin et al. 2017). A draw
(:func:`randomised`) keeps the flight model, the sensing mode and the wind of the conditions
it starts from, scales each parameter of :data:`RANGES` of the flight model's documented
vehicle by a factor uniform in its range, and draws the command latency uniformly from
:data:`LATENCIES`. The draws are in :attr:`~nasfm.sim.conditions.Conditions.vehicle`, so the
conditions say what was flown (their label lists the drawn values).
"""

from __future__ import annotations

import numpy as np

from .conditions import Conditions

__all__ = ["LATENCIES", "RANGES", "can_randomise", "randomised"]

#: Per flight model: vehicle field -> (low, high) factor on its documented value. The
#: quadrotor: mass (payload, battery), motor lag, the autopilot's attitude gains (tuning),
#: rotor drag; the AR.Drone: the response times of its velocity and tilt loops (not
#: published; the documented ones are chosen, see ``ARDroneParams``) and its drag.
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "quadrotor": {
        "mass": (0.85, 1.15),
        "tau_motor": (0.7, 1.5),
        "kp_att": (0.8, 1.2),
        "kd_att": (0.8, 1.2),
        "k_rotor_drag": (0.5, 1.5),
    },
    "ardrone": {
        "tau_velocity": (0.7, 1.5),
        "tau_tilt": (0.7, 1.5),
        "tau_vz": (0.7, 1.5),
        "drag": (0.5, 2.0),
    },
}

#: Command latencies drawn, control steps (a radio link and an on-board loop: one or two).
LATENCIES = (1, 2)


def can_randomise(conditions: Conditions) -> bool:
    """Whether :func:`randomised` has a vehicle of ``conditions`` to vary (not the ideal drone)."""
    return conditions.flight in RANGES


def randomised(conditions: Conditions, rng: np.random.Generator) -> Conditions:
    """A draw of ``conditions`` with its vehicle and command latency randomised.

    Raises:
        ValueError: ``conditions`` fly the ideal point mass (it has no vehicle to vary).
    """
    if not can_randomise(conditions):
        raise ValueError(f"flight {conditions.flight!r} has no vehicle to randomise")
    ranges = RANGES[conditions.flight]
    base = conditions.vehicle_params()
    vehicle = tuple(
        (name, float(getattr(base, name) * rng.uniform(lo, hi)))
        for name, (lo, hi) in ranges.items()
    )
    latency = int(rng.choice(LATENCIES))
    sensing = conditions.sensing.model_copy(update={"command_latency": latency})
    return Conditions.model_validate(
        {**conditions.model_dump(), "vehicle": vehicle, "sensing": sensing.model_dump()}
    )
