"""Vehicle parameter sets: validated, frozen, overridable from YAML.

Two vehicles, SI units throughout, world frame z up (ROS REP 103), body frame
FLU (x forward, y left, z up):

* :class:`QuadrotorParams` — a rigid-body quadrotor and its on-board cascaded
  autopilot, flown by :class:`~nasfm.sim.flight.quadrotor.QuadrotorFlight`.
  The defaults are a Crazyflie 2.x as published in RotorPy's
  ``rotorpy/vehicles/crazyflie_params.py`` (RotorPy 3.0.0, Folk et al. 2023,
  which cites Förster 2015, "System Identification of the Crazyflie 2.0 Nano
  Quadrocopter", ETH Zürich, and Bitcraze's thrust measurements).
* :class:`ARDroneParams` — the Parrot AR.Drone 2.0 of the thesis behind its
  velocity-command interface, flown by
  :class:`~nasfm.sim.flight.ardrone.ARDroneFlight`. Limits from the AR.Drone
  SDK 2.0 Developer Guide (Piskorski et al., Parrot 2012, configuration keys
  ``control:euler_angle_max``, ``control:control_vz_max``) and Parrot's
  published specification (mass 380 g with the outdoor hull, 420 g with the
  indoor hull; top speed 5 m/s).

Either loads from a YAML mapping of field names to values (missing fields keep
their defaults) with :meth:`from_yaml`; a bad file raises
:class:`VehicleFileError` with one line ``FILE: field: reason``.
"""

from __future__ import annotations

import math
import os
from typing import Any, Self

import numpy as np
import yaml  # pyyaml: a core dependency of nasfm (environment files use it too)
from pydantic import Field, model_validator

from ...config import A_MAX, V_MAX, Frozen
from ...loaders import InputError, load_yaml, read_text, validate

__all__ = [
    "ARDRONE",
    "CRAZYFLIE",
    "VEHICLES",
    "ARDroneParams",
    "QuadrotorParams",
    "VehicleFileError",
]

GRAVITY = 9.81  # m/s², the value RotorPy uses

#: Largest vehicle file read, bytes.
MAX_VEHICLE_BYTES = 100_000


class VehicleFileError(InputError):
    """A vehicle file that cannot be read or validated (one line: ``FILE: field: reason``)."""


class _Vehicle(Frozen):
    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> Self:
        """Read a parameter set from a YAML mapping; missing fields keep their defaults.

        Args:
            path: the YAML file.

        Raises:
            VehicleFileError: one line ``FILE: field: reason``.
        """
        text = read_text(path, MAX_VEHICLE_BYTES, VehicleFileError)
        data = load_yaml(text, str(path), VehicleFileError)
        return validate(cls, data, str(path), VehicleFileError, empty_ok=True)

    def to_yaml(self) -> str:
        """The YAML text of every field (round-trips through :meth:`from_yaml`)."""
        data: dict[str, Any] = self.model_dump(mode="json")
        return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


class QuadrotorParams(_Vehicle):
    """A rigid-body X quadrotor and its on-board autopilot; defaults: Crazyflie 2.x.

    Physical values are RotorPy 3.0.0's ``crazyflie_params.quad_params`` (source
    there: Förster 2015 system identification; k_thrust inferred from 14.5 g of
    thrust at 2500 rad/s; k_moment and the rotor drag "mostly made up" by its
    authors). Rotors sit at ``arm_length`` on the body diagonals, numbered
    front-left, front-right, rear-right, rear-left: ``r_i = arm_length *
    (±1/√2, ±1/√2, 0)`` in the order (+,+), (+,-), (-,-), (-,+), spinning
    ``rotor_directions`` (+1 makes a +z yaw moment).

    Forces (body frame) per rotor i of speed ω_i (rad/s) and local airspeed
    ``u_i = R^T (v - wind) + Ω × r_i`` (m/s): thrust ``k_thrust ω_i²`` along
    +z_B, rotor drag ``-ω_i diag(k_rotor_drag, k_rotor_drag, k_inflow) u_i``;
    yaw moment ``dir_i k_moment ω_i²``; parasitic drag at the centre of mass
    ``-|u| diag(c_drag) u`` with ``u = R^T (v - wind)``.

    Autopilot gains (RotorPy's cmd_acc low-level controller): the attitude PD
    ``kp_att`` (1/s²) and ``kd_att`` (1/s), written as a cascade: attitude P of
    gain ``kp_att / kd_att`` gives a body-rate setpoint (clipped to
    ``rate_max``) that a rate P loop of gain ``kd_att`` follows.
    """

    mass: float = Field(0.03, gt=0, description="kg (RotorPy crazyflie_params)")
    ixx: float = Field(1.43e-5, gt=0, description="body x moment of inertia, kg·m²")
    iyy: float = Field(1.43e-5, gt=0, description="body y moment of inertia, kg·m²")
    izz: float = Field(2.89e-5, gt=0, description="body z moment of inertia, kg·m²")
    arm_length: float = Field(0.043, gt=0, description="centre of mass to rotor hub, m")
    rotor_directions: tuple[int, int, int, int] = Field(
        (1, -1, 1, -1), description="spin sign of each rotor (+1: +z yaw moment)"
    )
    k_thrust: float = Field(2.3e-8, gt=0, description="rotor thrust coefficient, N/(rad/s)²")
    k_moment: float = Field(7.8e-10, ge=0, description="rotor yaw moment coefficient, N·m/(rad/s)²")
    k_rotor_drag: float = Field(
        1.02506e-6, ge=0, description="rotor in-plane drag (H force), N/((rad/s)(m/s))"
    )
    k_inflow: float = Field(
        7.553e-7, ge=0, description="induced inflow coefficient, N/((rad/s)(m/s))"
    )
    c_drag: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="parasitic drag per body axis, N/(m/s)²"
    )
    tau_motor: float = Field(0.072, gt=0, description="first-order motor time constant, s")
    rotor_speed_min: float = Field(0.0, ge=0, description="rad/s")
    rotor_speed_max: float = Field(2500.0, gt=0, description="rad/s")
    gravity: float = Field(GRAVITY, gt=0, description="m/s²")
    # on-board autopilot
    kp_att: float = Field(310.0, gt=0, description="attitude P gain, 1/s² (RotorPy kp_att)")
    kd_att: float = Field(57.0, gt=0, description="attitude D / body-rate gain, 1/s (kd_att)")
    tilt_max: float = Field(
        math.radians(30.0),
        gt=0,
        lt=math.pi / 2,
        description="largest tilt of the thrust setpoint from vertical, rad (30°: "
        "ArduCopter's default lean-angle limit; RotorPy's cmd_acc has none)",
    )
    rate_max: float = Field(10.0, gt=0, description="body-rate setpoint limit (norm), rad/s")
    a_max: float = Field(
        A_MAX, gt=0, description="command clip per axis, m/s² (as the ideal model)"
    )
    v_max: float = Field(
        V_MAX,
        gt=0,
        description="speed above which the autopilot brakes (soft limit; inf disables), m/s",
    )
    k_v_limit: float = Field(2.0, ge=0, description="braking gain above v_max, 1/s")
    min_thrust_fraction: float = Field(
        0.1, gt=0, lt=1, description="vertical thrust setpoint floor, fraction of the weight"
    )

    @model_validator(mode="after")
    def _check(self) -> QuadrotorParams:
        if self.rotor_speed_min >= self.rotor_speed_max:
            raise ValueError("rotor_speed_min must be below rotor_speed_max")
        if any(d not in (-1, 1) for d in self.rotor_directions):
            raise ValueError("rotor_directions must be +1 or -1")
        if self.thrust_max <= self.mass * self.gravity:
            raise ValueError(
                f"thrust at rotor_speed_max ({self.thrust_max:.4g} N) cannot lift the "
                f"weight ({self.mass * self.gravity:.4g} N)"
            )
        return self

    @property
    def inertia(self) -> np.ndarray:
        """(3,) principal moments of inertia, kg·m² (products of inertia are zero)."""
        return np.array([self.ixx, self.iyy, self.izz])

    @property
    def thrust_max(self) -> float:
        """Collective thrust at full rotor speed, N."""
        return 4.0 * self.k_thrust * self.rotor_speed_max**2

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed that holds the weight with the body level, rad/s."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.k_thrust))

    @property
    def rotor_positions(self) -> np.ndarray:
        """(4, 3) rotor hubs from the centre of mass, body frame, m."""
        s = self.arm_length / math.sqrt(2.0)
        return np.array([[s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0], [-s, s, 0.0]])

    @property
    def mixer(self) -> np.ndarray:
        """(4, 4) rotor thrusts (N) from [collective thrust N, moments x, y, z N·m].

        The inverse of the allocation ``[1; r_y; -r_x; dir·k_moment/k_thrust]``
        (moment of a +z_B thrust f at r is ``r × (0, 0, f)``).
        """
        r = self.rotor_positions
        alloc = np.vstack(
            [
                np.ones(4),
                r[:, 1],
                -r[:, 0],
                np.asarray(self.rotor_directions, float) * (self.k_moment / self.k_thrust),
            ]
        )
        return np.linalg.inv(alloc)


class ARDroneParams(_Vehicle):
    """A Parrot AR.Drone 2.0 behind its velocity-command interface (the thesis's drone).

    Sources: mass 0.42 kg with the indoor hull (Parrot specification); tilt
    limit: SDK 2.0 Developer Guide ``control:euler_angle_max``, settable
    0–0.52 rad (0–30°) for pitch and roll each, 0.35 rad (20°) here; vertical
    speed: ``control:control_vz_max``, settable 0.2–2.0 m/s, 1.0 m/s here;
    horizontal speed: Parrot's 5 m/s top speed, limited to 3 m/s here as the
    ideal model's v_max. The response time constants are not published: they
    are chosen so that the velocity follows a step of the command in about
    0.34 s (63 %, with no drag), the sluggish response the thesis describes.

    The on-board loop: desired tilt (per horizontal axis, like pitch and roll)
    ``atan((v_cmd - v) / (tau_velocity * g))`` clipped to ``tilt_max``; the
    tilt follows it first-order with ``tau_tilt``; the horizontal acceleration
    is ``g tan(tilt) - drag (v - wind)``. Vertically, the climb rate follows
    the commanded one (clipped to ``vz_max``) first-order with ``tau_vz``, the
    vertical acceleration clipped to ``az_max``.
    """

    mass: float = Field(0.42, gt=0, description="kg, with the indoor hull (Parrot)")
    tilt_max: float = Field(
        0.35, gt=0, le=0.52, description="pitch and roll limit, rad (SDK: 0–0.52)"
    )
    vz_max: float = Field(1.0, gt=0, le=2.0, description="climb-rate limit, m/s (SDK: 0.2–2)")
    v_max: float = Field(V_MAX, gt=0, le=5.0, description="horizontal speed command limit, m/s")
    a_max: float = Field(A_MAX, gt=0, description="controller acceleration clip per axis, m/s²")
    tau_velocity: float = Field(0.3, gt=0, description="velocity-loop time constant (1/P gain), s")
    tau_tilt: float = Field(0.1, gt=0, description="tilt response time constant, s")
    tau_vz: float = Field(0.4, gt=0, description="climb-rate response time constant, s")
    az_max: float = Field(3.0, gt=0, description="vertical acceleration limit, m/s²")
    drag: float = Field(0.1, ge=0, description="linear drag on the airspeed, 1/s")
    gravity: float = Field(GRAVITY, gt=0, description="m/s²")


#: the Crazyflie 2.x of RotorPy's crazyflie_params
CRAZYFLIE = QuadrotorParams()
#: the AR.Drone 2.0 of the thesis
ARDRONE = ARDroneParams()

#: vehicle parameter classes by name
VEHICLES: dict[str, type[_Vehicle]] = {"crazyflie": QuadrotorParams, "ardrone": ARDroneParams}
