"""Flight models: the drone phase of the step (see :mod:`nasfm.sim.flight.base`)."""

from .ardrone import ARDroneFlight, ARDroneState
from .base import FlightModel, FlightState
from .ideal import IdealFlight
from .quadrotor import QuadrotorFlight, QuadrotorState
from .vehicles import ARDRONE, CRAZYFLIE, ARDroneParams, QuadrotorParams, VehicleFileError

__all__ = [
    "ARDRONE",
    "CRAZYFLIE",
    "FLIGHT_MODELS",
    "ARDroneFlight",
    "ARDroneParams",
    "ARDroneState",
    "FlightModel",
    "FlightState",
    "IdealFlight",
    "QuadrotorFlight",
    "QuadrotorParams",
    "QuadrotorState",
    "VehicleFileError",
]

#: flight models by name (``--flight NAME``)
FLIGHT_MODELS: dict[str, type[FlightModel]] = {
    IdealFlight.name: IdealFlight,
    QuadrotorFlight.name: QuadrotorFlight,
    ARDroneFlight.name: ARDroneFlight,
}
