"""Flight models: the drone stage of the step (see :mod:`nasfm.sim.flight.base`)."""

from .base import FlightModel, FlightState

__all__ = ["FlightModel", "FlightState"]
