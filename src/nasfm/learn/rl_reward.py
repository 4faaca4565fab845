"""The batched environment's reward: the proxemic metric minus costs, the safety shaping.

:class:`RewardParams` weighs the terms of :class:`nasfm.learn.vector_env.BatchedCompanionEnv`'s
reward (its adapter :mod:`nasfm.gym_vector` documents the whole reward)::

    reward = metric - contact_cost - command_cost - proximity_cost - onset_cost

The safety shaping (every weight 0 by default, so the Gymnasium adapter's reward stays the
metric minus the per-frame contact and command costs; the RL fine-tuning sets them,
:data:`nasfm.learn.rl.RL_REWARD`). With ``c_p`` the drone's clearance to
the nearest person's body (the people's cylinders, radius and height of ``PeopleParams``, less
the drone's ``collision_radius``: 0 at contact) and ``c_o`` its clearance to the static world
(solids, floor, bounds: :func:`~nasfm.world.geometry.clearance`, less ``collision_radius``;
``obstacle_margin`` its own margin, by default ``proximity_margin``)::

    proximity_cost = proximity_cost          * (1 - clip(c_p / proximity_margin, 0, 1))²
                   + obstacle_proximity_cost * (1 - clip(c_o / obstacle_margin, 0, 1))²
    onset_cost     = person_onset_cost   per contact with a person begun in the frame
                   + obstacle_onset_cost per contact with anything else begun

both subtracted from the reward and each in ``info`` as its own term (``proximity_cost``,
``onset_cost``). ``end_on_person``: a frame touching a person ends the episode (terminated; its
``episode_stats`` outcome COLLISION), so the value of what would follow is lost too.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..config import Frozen, SimParams
from ..sim.state import WorldBatch
from ..world.geometry import clearance

__all__ = ["RewardParams", "obstacle_closeness", "person_clearance", "person_closeness"]


class RewardParams(Frozen):
    """The reward of the batched environment: the proxemic metric minus costs."""

    person_cost: float = Field(10.0, ge=0, description="per frame touching a person")
    obstacle_cost: float = Field(
        1.0, ge=0, description="per frame touching an obstacle, the floor or the bounds"
    )
    command_weight: float = Field(
        0.01, ge=0, description="times |a_t - a_(t-1)|² / a_max², the command's change"
    )
    person_onset_cost: float = Field(0.0, ge=0, description="per contact with a person begun")
    obstacle_onset_cost: float = Field(
        0.0, ge=0, description="per contact with an obstacle, the floor or the bounds begun"
    )
    proximity_cost: float = Field(
        0.0, ge=0, description="per frame at zero clearance to a person, falling to 0 at the margin"
    )
    obstacle_proximity_cost: float = Field(
        0.0, ge=0, description="per frame at zero clearance to the static world, likewise"
    )
    proximity_margin: float = Field(
        0.3, gt=0, description="clearance (beyond contact) where the proximity costs start, m"
    )
    obstacle_margin: float | None = Field(
        None, gt=0, description="the static world's own margin, m (None: proximity_margin)"
    )
    end_on_person: bool = Field(False, description="a frame touching a person ends the episode")


def person_clearance(world: WorldBatch, sim: SimParams) -> np.ndarray:
    """(B,) m: the drone's sphere's clearance to the nearest person's cylinder (0 at contact,
    negative inside; +inf with no person)."""
    pp = sim.people
    d = world.drone_pos
    rel = world.people_pos - d[:, None, :2]
    side = np.sqrt(np.sum(rel * rel, axis=2)) - pp.radius
    up = (d[:, 2] - pp.height)[:, None]
    outside = np.hypot(np.maximum(side, 0.0), np.maximum(up, 0.0))
    dist = np.where((side > 0) | (up > 0), outside, np.maximum(side, up))
    dist = np.where(world.people_mask, dist, np.inf)
    return dist.min(axis=1, initial=np.inf) - sim.collision_radius


def _closeness(c: np.ndarray, margin: float) -> np.ndarray:
    """(1 - clip(c / margin, 0, 1))²: 1 at contact, 0 from the margin on."""
    return (1.0 - np.clip(c / margin, 0.0, 1.0)) ** 2


def person_closeness(world: WorldBatch, sim: SimParams, reward: RewardParams) -> np.ndarray:
    """(B,) in [0, 1]: the person term's closeness (see the module)."""
    return _closeness(person_clearance(world, sim), reward.proximity_margin)


def obstacle_closeness(world: WorldBatch, sim: SimParams, reward: RewardParams) -> np.ndarray:
    """(B,) in [0, 1]: the static world's closeness (see the module)."""
    c = clearance(world.solids, world.drone_pos[:, None, :])[:, 0] - sim.collision_radius
    margin = reward.obstacle_margin or reward.proximity_margin
    return _closeness(c, margin)
