"""The simplest controllers: a fixed-offset follow-me mode and the straight flight of the
collision dataset."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..config import Frozen
from ..sim.state import WorldBatch

__all__ = ["FollowController", "FollowParams", "StraightController"]


class FollowParams(Frozen):
    """A follow-me autopilot mode: hold a fixed offset from the person, no obstacle avoidance."""

    offset: tuple[float, float, float] = Field(
        (0.0, -1.2, 2.2),
        description="offset from the person in the person's walking frame "
        "(forward, left, up), m: default 1.2 m to the right, at 2.2 m height",
    )
    kp: float = Field(2.0, gt=0, description="position gain, 1/s²")
    kd: float = Field(2.5, gt=0, description="velocity gain, 1/s")
    min_speed: float = Field(
        0.2, ge=0, description="below this walking speed the heading is held, m/s"
    )


class FollowController:
    """Fixed-offset follow-me: a PD law toward ``person + R(heading) offset``.

    The heading is the person's walking direction, held while the person stands
    still. Like the follow modes of common autopilots it knows nothing of
    obstacles or other people.
    """

    name = "follow"

    def __init__(self, params: FollowParams | None = None) -> None:
        self.params = params or FollowParams()
        self._heading: np.ndarray | None = None

    def reset(self, world: WorldBatch) -> None:
        d = world.goals[:, 0] - world.companion_pos
        n = np.linalg.norm(d, axis=1, keepdims=True)
        self._heading = np.where(n > 1e-9, d / np.maximum(n, 1e-12), [[1.0, 0.0]])

    def act(self, world: WorldBatch) -> np.ndarray:
        p = self.params
        if self._heading is None:
            self.reset(world)
        vel = world.companion_vel
        speed = np.linalg.norm(vel, axis=1, keepdims=True)
        moving = speed > p.min_speed
        self._heading = np.where(moving, vel / np.maximum(speed, 1e-12), self._heading)
        hx, hy = self._heading[:, 0], self._heading[:, 1]
        fwd, left, up = p.offset
        target = np.stack(
            [
                world.companion_pos[:, 0] + fwd * hx - left * hy,
                world.companion_pos[:, 1] + fwd * hy + left * hx,
                np.full(world.batch_size, up),
            ],
            axis=1,
        )
        target_vel = np.concatenate([vel, np.zeros((world.batch_size, 1))], axis=1)
        return p.kp * (target - world.drone_pos) + p.kd * (target_vel - world.drone_vel)


class StraightController:
    """Hold the initial velocity (zero acceleration): the flights of the Collision set."""

    name = "straight"

    def reset(self, world: WorldBatch) -> None:
        pass

    def act(self, world: WorldBatch) -> np.ndarray:
        return np.zeros((world.batch_size, 3))
