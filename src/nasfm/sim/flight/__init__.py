"""Flight models: the drone stage of the step (see :mod:`nasfm.sim.flight.base`)."""

from .base import FlightModel, FlightState
from .ideal import IdealFlight

__all__ = ["FLIGHT_MODELS", "FlightModel", "FlightState", "IdealFlight"]

#: Name -> flight model class (``--flight NAME``).
FLIGHT_MODELS: dict[str, type[FlightModel]] = {
    IdealFlight.name: IdealFlight,
}
