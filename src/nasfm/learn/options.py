"""The learned controller's option values and the error of a model folder that cannot make it
(no torch here: :mod:`nasfm.learn.learned` names controllers without the learning stack)."""

from __future__ import annotations

__all__ = ["CONSTANT_VELOCITY", "OFF", "SAFETY_SUFFIX", "VISITED_DETECTOR", "ModelSetError"]

#: Option values that switch a module off: constant velocity, no collision override.
CONSTANT_VELOCITY = "cv"
OFF = "off"
#: The name suffix of a learned controller flown over the braking safety filter.
SAFETY_SUFFIX = " + safety filter"
#: The collision detector also taught the states the DAgger policies visit (``nasfm reproduce``
#: trains it as ``collision-collision-mlp2-visited``).
VISITED_DETECTOR = "mlp2-visited"


class ModelSetError(ValueError):
    """A model folder that cannot make the asked-for controller (one line: folder and reason)."""
