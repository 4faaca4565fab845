"""The expert that plans on what the drone senses (``expert-sensed``).

The privileged expert (:mod:`nasfm.control.expert`) knows every person's future in the world
frame from ``reset`` (the people never react to the drone), and it plans against the obstacles
of the world it is shown at each frame. Under on-board sensing (``--sensing ...+seen``) the
world it is shown is the sensed one (:mod:`nasfm.sim.onboard`): the drone at its own estimate,
the obstacles from the range sensor's local memory in the frame of that estimate, the companion
by its tag fix measured from the drone. The people's futures, still in the world frame, then
stand off by the estimate's error. :class:`SensedExpertController` anchors them on what it is
shown: each frame it moves the world it is shown by the offset between the companion it sees
and the companion's known position now (the estimate's error, up to the tag's noise), so the
drone, the sensed obstacles and the people's futures share one frame. A command is an
acceleration, the same in any translated frame.

So its obstacles are only what the drone has sensed; of the people it keeps the privileged
futures, placed where the drone sees the companion. Flown on the map (no ``+seen``) it plans
on the map like the expert; with exact sensing, or people seen in the world frame, the offset
is the people's measurement noise alone.

:class:`SensedView` is the other way round, for a controller shown the truth that shows a part
of itself what the drone senses (DAgger's learner of a sensed variant, labelled by the
privileged expert from the truth: "learning by cheating"): flown under :func:`truth_flown` of
some conditions, it computes their sensed world from the truth each frame, the same draws as a
rollout under them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..sim.conditions import Conditions, Disturbances
from ..sim.sensing import SensingParams
from ..sim.state import WorldBatch
from .expert import ExpertController

__all__ = ["SensedExpertController", "SensedView", "shifted", "truth_flown"]


def shifted(world: WorldBatch, offset: np.ndarray) -> WorldBatch:
    """``world`` moved by ``offset`` (B, 2) m on the ground: the drone, the people and the
    obstacles (every solid's centre, the bounds)."""
    off = np.asarray(offset, dtype=np.float64)
    off3 = np.concatenate([off, np.zeros((off.shape[0], 1))], axis=1)
    s = world.solids
    param = s.param.copy()
    param[..., :2] += off[:, None, :]  # boxes, cylinders and spheres: centre x, y first
    bounds = s.bounds + np.where(s.has_bounds[:, None], np.tile(off3, 2), 0.0)
    solids = dataclasses.replace(s, param=param, bounds=bounds)
    statics = dataclasses.replace(world.statics, solids=solids)
    return world.replace(statics=statics, drone_pos=world.drone_pos + off3,
                         people_pos=world.people_pos + off[:, None, :])  # fmt: skip


class SensedExpertController(ExpertController):
    """The expert on the sensed world, its people's futures anchored on the seen companion."""

    name = "expert-sensed"

    def reset(self, world: WorldBatch) -> None:
        super().reset(world)
        self._people_mask = world.people_mask.copy()  # the futures' people, not the tracks

    def act(self, world: WorldBatch) -> np.ndarray:
        b = np.arange(world.batch_size)
        known = self._future[self._frame(world, [0])[:, 0], b, 0]  # the companion now
        anchored = shifted(world, known - world.people_pos[:, 0])
        statics = dataclasses.replace(anchored.statics, people_mask=self._people_mask)
        return super().act(anchored.replace(statics=statics))


def truth_flown(conditions: Conditions) -> Conditions:
    """``conditions`` with exact sensing, their command latency kept: the same flight, wind and
    delay, the controller shown the truth (it senses for itself with :class:`SensedView`)."""
    exact = SensingParams(command_latency=conditions.sensing.command_latency)
    return conditions.model_copy(update={"sensing": exact})


class SensedView:
    """The world as sensed under ``conditions`` (the drone's estimate and, with ``+seen``, the
    range sensor's memory and the camera's tracks), computed from the true world each frame.

    ``reset`` with the initial batch, then call once per frame with the true world; every draw
    is counter-based, so it shows what a rollout under ``conditions`` would show.
    """

    def __init__(self, conditions: Conditions) -> None:
        self.conditions = conditions
        self._senses: Disturbances | None = None

    def reset(self, world: WorldBatch) -> None:
        self._senses = Disturbances(self.conditions, world)

    def __call__(self, world: WorldBatch) -> WorldBatch:
        if self._senses is None:
            raise RuntimeError("SensedView: reset it with the initial batch first")
        return self._senses.seen(world)
