"""Teleoperation input: keyboard and game pad to a normalised command; the B = 1 controller."""

from __future__ import annotations

import dataclasses
import enum
import os
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from pydantic import Field

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402  (after the prompt is hidden)

from ..config import Frozen, SimParams  # noqa: E402
from ..sim.state import WorldBatch  # noqa: E402

#: Look-ahead of the companion's predicted position drawn as a red circle, s (thesis Fig. 4.1).
PREDICTION_HORIZON = 1.0

# ----------------------------------------------------------------------------- commands


@dataclasses.dataclass(frozen=True)
class Command:
    """What the pilot asks for in one frame.

    Attributes:
        axes: (3,) in [-1, 1] each, world/camera frame: x to the right, y forward (up the
            screen), z up; 1 is the drone's full acceleration along that axis.
        brake: accelerate against the velocity instead (the axes are ignored).
    """

    axes: tuple[float, float, float] = (0.0, 0.0, 0.0)
    brake: bool = False


@runtime_checkable
class InputDevice(Protocol):
    """Something a person drives: fed every pygame event, asked for a :class:`Command`."""

    @property
    def quit_requested(self) -> bool:
        """The pilot asked to end the episode (Esc, Q, or the window closed)."""
        ...

    def handle(self, event: pygame.event.Event) -> None:
        """Update the device's state from one event."""
        ...

    def command(self) -> Command:
        """The command of the current state."""
        ...


# ----------------------------------------------------------------------------- keyboard

#: key -> (axis, sign) of the horizontal and vertical acceleration keys.
_AXIS_KEYS: dict[int, tuple[int, int]] = {
    pygame.K_RIGHT: (0, 1),
    pygame.K_d: (0, 1),
    pygame.K_LEFT: (0, -1),
    pygame.K_a: (0, -1),
    pygame.K_UP: (1, 1),
    pygame.K_w: (1, 1),
    pygame.K_DOWN: (1, -1),
    pygame.K_s: (1, -1),
    pygame.K_r: (2, 1),
    pygame.K_PAGEUP: (2, 1),
    pygame.K_f: (2, -1),
    pygame.K_PAGEDOWN: (2, -1),
}
_BRAKE_KEYS = frozenset({pygame.K_SPACE})
_QUIT_KEYS = frozenset({pygame.K_ESCAPE, pygame.K_q})

_KEYBOARD_HELP = (
    ("arrows / W A S D", "accelerate right, left, forward (up the screen), back"),
    ("R / F, PageUp / PageDown", "climb / descend"),
    ("space (hold)", "brake: accelerate against the velocity"),
    ("Esc / Q", "end the episode (it is saved)"),
)


class KeyboardDevice:
    """Keys held down -> full acceleration along their axis (3 m/s² per axis by default).

    The held keys are tracked from KEYDOWN / KEYUP events; losing the window's focus releases
    them all (a key released in another window sends no KEYUP here).
    """

    def __init__(self) -> None:
        self._held: set[int] = set()
        self._quit = False

    @property
    def quit_requested(self) -> bool:
        return self._quit

    @property
    def held(self) -> frozenset[int]:
        """The pygame key codes held down now."""
        return frozenset(self._held)

    def handle(self, event: pygame.event.Event) -> None:
        if event.type == pygame.KEYDOWN:
            self._held.add(event.key)
            if event.key in _QUIT_KEYS:
                self._quit = True
        elif event.type == pygame.KEYUP:
            self._held.discard(event.key)
        elif event.type == pygame.WINDOWFOCUSLOST:
            self._held.clear()
        elif event.type == pygame.QUIT:
            self._quit = True

    def command(self) -> Command:
        axes = [0, 0, 0]
        for key in self._held:
            if key in _AXIS_KEYS:
                axis, sign = _AXIS_KEYS[key]
                axes[axis] += sign
        x, y, z = (float(max(-1, min(1, a))) for a in axes)
        return Command((x, y, z), brake=bool(self._held & _BRAKE_KEYS))


# ----------------------------------------------------------------------------- game pad


def apply_deadzone(stick: Sequence[float] | np.ndarray, deadzone: float) -> np.ndarray:
    """Radial dead zone with rescaling: a stick's raw deflection -> a command in the unit ball.

    Deflections of length ``<= deadzone`` give 0; beyond, the length is mapped linearly from
    ``(deadzone, 1]`` onto ``(0, 1]`` (so the command starts from 0 at the zone's edge, with no
    jump) and capped at 1; the direction is kept.

    Args:
        stick: (k,) raw axis values in [-1, 1] (k = 2 for a stick, 1 for a single axis).
        deadzone: in [0, 1).

    Returns:
        (k,) float64, length <= 1.
    """
    v = np.asarray(stick, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if n <= deadzone:
        return np.zeros_like(v)
    return v / n * min((n - deadzone) / (1.0 - deadzone), 1.0)


class GamepadParams(Frozen):
    """Layout and dead zone of a game pad read through ``pygame.joystick``.

    The axis numbers are SDL's joystick axes. The defaults fit Xbox and PlayStation pads on
    Linux (axes: 0/1 left stick, 3/4 right stick); on Windows (XInput) the right stick's
    vertical axis is 3.
    """

    deadzone: float = Field(0.15, ge=0, lt=1, description="radial dead zone of each stick")
    x_axis: int = Field(0, ge=0, description="left stick horizontal: right = +")
    y_axis: int = Field(1, ge=0, description="left stick vertical: down = + (SDL), flipped")
    z_axis: int = Field(4, ge=0, description="right stick vertical: down = + (SDL), flipped")
    brake_button: int | None = Field(0, ge=0, description="button held to brake (A / cross)")
    quit_button: int | None = Field(None, ge=0, description="button that ends the episode")


class GamepadDevice:
    """Left stick = horizontal acceleration, right stick (vertical) = climb / descend.

    Axis and button state is tracked from JOY* events (a test can post them), filtered to one
    joystick when it is known. The keyboard works alongside it (its axes add, capped at 1), so
    Esc / Q end the episode and space brakes. If the pad is unplugged the device brakes until
    it comes back.
    """

    def __init__(self, params: GamepadParams | None = None, instance_id: int | None = None):
        """Make a game pad device that opens nothing (see :meth:`open` for a real pad).

        Args:
            params: layout and dead zone.
            instance_id: the joystick's SDL instance id; events of others are ignored
                (None: accept every joystick's events).
        """
        self.params = params or GamepadParams()
        self.instance_id = instance_id
        self.keyboard = KeyboardDevice()
        self._raw: dict[int, float] = {}
        self._buttons: set[int] = set()
        self._quit = False
        self._lost = False
        self._joystick: object | None = None  # keeps an opened pygame joystick alive

    @classmethod
    def open(cls, index: int = 0, params: GamepadParams | None = None) -> GamepadDevice:
        """Open joystick ``index`` with pygame (the display must be initialised).

        Raises:
            ValueError: no such joystick.
        """
        pygame.joystick.init()
        count = pygame.joystick.get_count()
        if index >= count:
            raise ValueError(
                f"no game pad {index} found (pygame sees {count}): connect one, "
                "or use --device keyboard"
            )
        joystick = pygame.joystick.Joystick(index)
        joystick.init()
        device = cls(params, instance_id=joystick.get_instance_id())
        device._joystick = joystick
        return device

    @property
    def quit_requested(self) -> bool:
        return self._quit or self.keyboard.quit_requested

    def _mine(self, event: pygame.event.Event) -> bool:
        return self.instance_id is None or getattr(event, "instance_id", None) == self.instance_id

    def handle(self, event: pygame.event.Event) -> None:
        self.keyboard.handle(event)
        if event.type == pygame.JOYAXISMOTION and self._mine(event):
            self._raw[event.axis] = float(event.value)
        elif event.type == pygame.JOYBUTTONDOWN and self._mine(event):
            self._buttons.add(event.button)
            if self.params.quit_button is not None and event.button == self.params.quit_button:
                self._quit = True
        elif event.type == pygame.JOYBUTTONUP and self._mine(event):
            self._buttons.discard(event.button)
        elif event.type == pygame.JOYDEVICEREMOVED and self._mine(event):
            self._raw.clear()
            self._buttons.clear()
            self._lost = True
        elif event.type == pygame.JOYDEVICEADDED:
            self._lost = False

    def axes_from_raw(self, left_x: float, left_y: float, right_y: float) -> np.ndarray:
        """Raw SDL axis values -> (3,) command axes, world frame (x right, y forward, z up).

        SDL's vertical axes grow downward, so pushing a stick forward gives +y (left) or +z
        (right). Each stick has its own radial dead zone (:func:`apply_deadzone`).
        """
        dz = self.params.deadzone
        xy = apply_deadzone((left_x, -left_y), dz)
        (z,) = apply_deadzone((-right_y,), dz)
        return np.array([xy[0], xy[1], z])

    def command(self) -> Command:
        p = self.params
        raw = self._raw
        stick = self.axes_from_raw(raw.get(p.x_axis, 0.0), raw.get(p.y_axis, 0.0),
                                   raw.get(p.z_axis, 0.0))  # fmt: skip
        keys = self.keyboard.command()
        axes = np.clip(stick + np.asarray(keys.axes), -1.0, 1.0)
        pressed = p.brake_button is not None and p.brake_button in self._buttons
        brake = keys.brake or pressed or self._lost
        return Command((float(axes[0]), float(axes[1]), float(axes[2])), brake=brake)


_GAMEPAD_HELP = (
    ("left stick", "accelerate horizontally (forward = up the screen)"),
    ("right stick (up / down)", "climb / descend"),
    ("button 0 (A / cross), or space", "brake: accelerate against the velocity"),
    ("Esc / Q on the keyboard", "end the episode (it is saved)"),
)


class DeviceKind(enum.StrEnum):
    """The input devices :func:`run_teleop` can build by name."""

    KEYBOARD = "keyboard"
    GAMEPAD = "gamepad"


_DEVICES: dict[DeviceKind, Callable[[], InputDevice]] = {
    DeviceKind.KEYBOARD: KeyboardDevice,
    DeviceKind.GAMEPAD: GamepadDevice.open,
}
_HELP: dict[DeviceKind, tuple[tuple[str, str], ...]] = {
    DeviceKind.KEYBOARD: _KEYBOARD_HELP,
    DeviceKind.GAMEPAD: _GAMEPAD_HELP,
}


def _kind(device: str | DeviceKind) -> DeviceKind:
    try:
        return DeviceKind(device)
    except ValueError:
        known = ", ".join(k.value for k in DeviceKind)
        raise ValueError(f"unknown input device {device!r}: choose one of {known}") from None


def make_device(device: str | DeviceKind) -> InputDevice:
    """Build an input device by name (``keyboard`` or ``gamepad``).

    Raises:
        ValueError: unknown name, or no game pad connected.
    """
    return _DEVICES[_kind(device)]()


def key_help(device: str | DeviceKind = DeviceKind.KEYBOARD) -> list[str]:
    """Lines explaining the controls of a device, for a terminal."""
    rows = _HELP[_kind(device)]
    width = max(len(k) for k, _ in rows)
    return [f"  {k:<{width}}  {what}" for k, what in rows]


# ----------------------------------------------------------------------------- controller


class TeleopController:
    """A person's commands as a :class:`~nasfm.sim.rollout.Controller` (B = 1).

    Axes scale to the simulator's per-axis limit ``a_max`` (3 m/s² by default); braking
    accelerates against each velocity component, as hard as the limit allows, without
    overshooting zero in one step.
    """

    name = "teleop"

    def __init__(self, device: InputDevice, params: SimParams | None = None) -> None:
        self.device = device
        self.params = params or SimParams()
        self.last_command = Command()

    def reset(self, world: WorldBatch) -> None:
        if world.batch_size != 1:
            raise ValueError(
                f"teleoperation flies one environment, got a batch of {world.batch_size}"
            )
        self.last_command = Command()

    def act(self, world: WorldBatch) -> np.ndarray:
        """(1, 3) m/s², world frame."""
        cmd = self.device.command()
        self.last_command = cmd
        a_max = self.params.a_max
        if cmd.brake:
            return np.clip(-world.drone_vel / self.params.dt, -a_max, a_max)
        return a_max * np.clip(np.asarray(cmd.axes, dtype=np.float64), -1.0, 1.0)[None, :]
