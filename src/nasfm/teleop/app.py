"""The teleoperation loop: events -> device -> controller -> step -> view; the episode is saved."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402  (after the prompt is hidden)

from .._threads import single_threaded  # noqa: E402
from ..config import FeatureParams, SimParams  # noqa: E402
from ..episodes.store import save_episode  # noqa: E402
from ..sim.engine import step  # noqa: E402
from ..sim.episode import Episode  # noqa: E402
from ..sim.rollout import Tape
from ..sim.state import Outcome, WorldBatch, from_specs  # noqa: E402
from ..world.metric import proxemic_score  # noqa: E402
from ..world.spec import EnvSpec  # noqa: E402
from .devices import DeviceKind, GamepadDevice, InputDevice, TeleopController, make_device
from .view import TeleopView

# ----------------------------------------------------------------------------- the loop


def run_teleop(
    spec: EnvSpec,
    out_path: str | os.PathLike[str] | None,
    device: str | DeviceKind | InputDevice = DeviceKind.KEYBOARD,
    realtime: bool = True,
    max_steps: int | None = None,
    event_source: Callable[[int], Iterable[pygame.event.Event]] | None = None,
    *,
    params: SimParams | None = None,
    size: tuple[int, int] = (1000, 720),
) -> Episode:
    """Let a person fly the drone in ``spec`` in a live view; record and save the episode.

    Each frame: the events of the frame are fed to the device, the controller turns its command
    into an acceleration, the world is stepped, the view is drawn and, when ``realtime``, the
    loop waits to keep 30 Hz. The episode ends when the environment does (the companion reached
    its last goal, the time limit, a contact that ends it), after ``max_steps`` steps, or when
    the pilot ends it (Esc / Q / closing the window; Ctrl+C in the terminal too). It is
    recorded frame by frame as :func:`~nasfm.sim.rollout.rollout_world` records it; an episode
    the pilot or ``max_steps`` cut short keeps the outcome ``RUNNING``.

    Args:
        spec: the environment.
        out_path: the episode file to write (Parquet, :func:`~nasfm.episodes.store.save_episode`);
            None: do not save.
        device: ``"keyboard"``, ``"gamepad"``, or an :class:`InputDevice`.
        realtime: hold 30 Hz (``False`` runs as fast as it can, e.g. in tests).
        max_steps: stop after this many steps (default: the environment's time limit).
        event_source: ``f(frame) -> events`` posted to pygame's queue before frame ``frame``
            is commanded (to drive the loop from a test or a script).
        params: simulator settings.
        size: window size, px.

    Returns:
        The recorded episode (controller ``"teleop"``).

    Raises:
        ValueError: unknown device name, or no game pad connected.
        pygame.error: no display could be opened.
    """
    params = params or SimParams()
    world = from_specs([spec], params=params)
    limit = int(world.max_steps[0]) if max_steps is None else int(max_steps)
    rec = _Recorder(Tape(limit + 1, 1, world.people_pos.shape[1]))
    # One environment has nothing to share out between threads, and waking numba's thread
    # pool costs milliseconds per step on a busy machine; restored afterwards.
    with single_threaded():
        try:
            view = TeleopView(spec, size=size, sim_params=params)
            dev = device if isinstance(device, InputDevice) else make_device(device)
            if isinstance(dev, GamepadDevice):
                view.hint = ("left stick move · right stick up, down · button 0 / space brake"
                             " · Esc end")  # fmt: skip
            controller = TeleopController(dev, params)
            controller.reset(world)
            pygame.event.clear()
            rec.record(0, world)
            view.draw(world, mean_metric=rec.score_sum)
            world, stopped = _fly(world, limit, dev, controller, view, rec, params, realtime,
                                  event_source)  # fmt: skip
        finally:
            pygame.quit()

    outcome = Outcome(int(world.outcome[0]))
    if outcome == Outcome.RUNNING and not stopped and max_steps is None:
        outcome = Outcome.TIMEOUT
    episode = rec.tape.episode(0, rec.last + 1, world.people_mask[0], spec,
                               TeleopController.name, outcome, params.dt)  # fmt: skip
    if out_path is not None:
        save_episode(episode, Path(out_path))
    return episode


class _Recorder:
    """The episode's frames as they are flown, and the running proxemic score."""

    def __init__(self, tape: Tape) -> None:
        self.tape = tape
        self.centre = np.array([0.0, 0.0, FeatureParams().centre_height])
        self.score_sum = 0.0
        self.last = 0  # the last recorded frame

    def record(self, t: int, w: WorldBatch) -> None:
        """Store frame ``t`` of ``w`` and add its proxemic score."""
        self.tape.record(t, w)
        self.centre[:2] = w.companion_pos[0]
        self.score_sum += float(proxemic_score(self.centre, w.drone_pos[0]))
        self.last = t


def _fly(world, limit, dev, controller, view, rec, params, realtime, event_source):
    """The frame loop: events, command, step, record, draw. Returns (world, stopped by pilot)."""
    clock = pygame.time.Clock()
    try:
        while rec.last < limit and not world.done[0]:
            t = rec.last
            if event_source is not None:
                for event in event_source(t):
                    pygame.event.post(event)
            for event in pygame.event.get():
                dev.handle(event)
            if dev.quit_requested:
                return world, True
            accel = np.asarray(controller.act(world), dtype=np.float64)
            nxt = step(world, accel, params)
            rec.tape.acc[t] = nxt.drone_acc
            rec.record(t + 1, nxt)
            world = nxt
            view.draw(world, mean_metric=rec.score_sum / (rec.last + 1),
                      command=controller.last_command)  # fmt: skip
            if realtime:
                clock.tick(round(1.0 / params.dt))
    except KeyboardInterrupt:
        rec.tape.acc[rec.last] = 0.0  # the last frame commands nothing
        return world, True
    return world, False
