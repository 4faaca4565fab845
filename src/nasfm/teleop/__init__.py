"""Teleoperation (SPEC §12; thesis 4.1.2-4.1.3): a person flies the drone in a live view.

The thesis's expert flew the drone with a game pad while watching the simulator's view, in which
a red circle on the floor marked where the companion would be 1 s later (thesis Fig. 4.1). This
module does the same with pygame, and records the flight exactly like any other episode:

- an input device turns keys or sticks into a normalised :class:`Command`
  (:class:`KeyboardDevice`, :class:`GamepadDevice`). Devices keep their state from the events fed
  to :meth:`~InputDevice.handle`, never from ``pygame.key.get_pressed``, so events a test posts
  drive them exactly like real ones;
- :class:`TeleopController` (B = 1) scales the command to the drone's acceleration limit; it is a
  :class:`~nasfm.sim.rollout.Controller` like any other;
- :class:`TeleopView` draws the world top down at 30 Hz, following the companion;
- :func:`run_teleop` runs the loop and saves the episode (controller name ``"teleop"``).

Command frame: the view never rotates, so the camera frame is the world frame: +x is to the right
of the screen, +y up the screen ("forward"), +z is height. Units: m, m/s, m/s², s.

Keyboard: arrows or WASD accelerate horizontally, R / F or PageUp / PageDown up / down, space
brakes (accelerates against the velocity), Esc or Q ends the episode. Game pad: left stick
horizontal, right stick vertical (height), button 0 brakes; the keyboard keys work as well.
"""

from .app import run_teleop
from .devices import (
    PREDICTION_HORIZON,
    Command,
    DeviceKind,
    GamepadDevice,
    GamepadParams,
    InputDevice,
    KeyboardDevice,
    TeleopController,
    apply_deadzone,
    key_help,
    make_device,
)
from .view import TeleopView

__all__ = [
    "PREDICTION_HORIZON",
    "Command",
    "DeviceKind",
    "GamepadDevice",
    "GamepadParams",
    "InputDevice",
    "KeyboardDevice",
    "TeleopController",
    "TeleopView",
    "apply_deadzone",
    "key_help",
    "make_device",
    "run_teleop",
]
