"""Controllers: anything with ``act(world) -> accel (B, 3)``. Look a baseline up by name.

The learned controller is built from trained models (:class:`nasfm.learn.modelset.ModelSet`);
:func:`nasfm.evaluation.controllers.parse_controller` reads any controller named on the command
line, learned ones included.
"""

from __future__ import annotations

from collections.abc import Callable

from ..sim.rollout import Controller
from .asfm import ASFMController, load_params
from .expert import ExpertController
from .sensed import SensedExpertController
from .simple import FollowController, StraightController

__all__ = ["CONTROLLERS", "Controller", "make_controller"]

#: Name -> factory taking the text after ``name:`` (or None).
CONTROLLERS: dict[str, Callable[[str | None], Controller]] = {
    "follow": lambda arg: FollowController(),
    "straight": lambda arg: StraightController(),
    "expert": lambda arg: ExpertController(),
    "expert-sensed": lambda arg: SensedExpertController(),
    "asfm": lambda arg: _asfm(arg),
}


def _asfm(arg: str | None) -> Controller:
    """The ASFM baseline: default parameters, or those of the YAML file ``arg``."""
    return ASFMController(load_params(arg) if arg else None)


def make_controller(spec: str) -> Controller:
    """Build a controller from ``NAME`` or ``NAME:ARGUMENT`` (e.g. ``asfm:params.yaml``).

    Raises:
        ValueError: unknown name, listing the known ones.
    """
    name, _, arg = spec.partition(":")
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        known = ", ".join(sorted(CONTROLLERS))
        raise ValueError(f"unknown controller {name!r}: choose one of {known}") from None
    return factory(arg or None)
