"""The controller core's guards: every input checked, the stamps kept in order, each failure said.

Transport-free (numpy only), shared by every node built on :class:`~nasfm.deploy.core.
ControllerCore` (ROS 1 today, any other transport tomorrow):

- :class:`Fault`: one failure: ``key`` (its cause, ``"<source>: <check>"``: what "once per
  cause" counts) and ``text`` (one line: which input, which value, why);
- :func:`check_vector`, :func:`check_orientation`, :func:`check_stamp`, :func:`check_frame`:
  the checks of one message's fields (finite, the right size, in range, the right frame);
- :class:`StampOrder`: the stamps of one input strictly increasing (a repeated or older stamp
  is refused); a source whose stamps run behind the newest one, in order, for
  ``restart_after`` s restarted its clock, and the guard follows it (so one bogus stamp far
  in the future holds the drone in hover for that long, not forever);
- :class:`Reporter`: the lines for the log and the status topic, once per cause and at most
  one per cause every ``period`` s of the caller's clock (a cause that persists is not said
  again; one that comes back is, after ``period``).

Units: s, m, m/s. Quaternions ``(x, y, z, w)`` as in ROS messages.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

__all__ = [
    "MAX_STAMP",
    "Fault",
    "Reporter",
    "StampOrder",
    "check_frame",
    "check_orientation",
    "check_stamp",
    "check_vector",
    "yaw_of_quaternion",
]

#: s, the largest stamp accepted: ROS 1 time (uint32 seconds) and ROS 2 time fit below it.
MAX_STAMP = 2.0**32
#: The largest deviation of an orientation quaternion's norm from 1 accepted.
QUATERNION_TOLERANCE = 1e-2


@dataclasses.dataclass(frozen=True)
class Fault:
    """One failure of an input, the clock, a model or the chain.

    Attributes:
        key: its cause, ``"<source>: <check>"`` (``"drone: not finite"``): reports are once
            per key.
        text: one line naming the input, the value and the reason.
    """

    key: str
    text: str


def _fmt(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in np.asarray(values, dtype=np.float64)) + ")"


def check_vector(
    source: str, field: str, value, size: int, limit: float, unit: str
) -> tuple[np.ndarray, Fault | None]:
    """``value`` as a float64 ``(size,)`` array whose norm is at most ``limit``.

    Returns:
        (the array (zeros when refused), None or the :class:`Fault` that refuses it).
    """
    try:
        vals = np.asarray(value, dtype=np.float64).reshape(-1)[:size].tolist()
    except (TypeError, ValueError):
        vals = []
    if len(vals) < size:
        return np.zeros(size), Fault(
            f"{source}: not a vector", f"{source}: {field} is not {size} numbers"
        )
    if not all(map(math.isfinite, vals)):
        return np.zeros(size), Fault(
            f"{source}: not finite", f"{source}: {field} {_fmt(vals)} is not finite"
        )
    norm = math.hypot(*vals)  # (python floats: no overflow, no numpy per call: fast)
    if norm > limit:
        return np.zeros(size), Fault(
            f"{source}: out of range",
            f"{source}: {field} {_fmt(vals)} is beyond {limit:g} {unit} from zero",
        )
    return np.array(vals), None


def yaw_of_quaternion(q: np.ndarray) -> float:
    """rad, the rotation about z of a quaternion ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def check_orientation(source: str, value) -> tuple[float, Fault | None]:
    """The yaw (rad) of an orientation quaternion ``(x, y, z, w)``, refused unless unit-norm."""
    q, fault = check_vector(source, "orientation", value, 4, math.inf, "")
    if fault is not None:
        return 0.0, fault
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        return 0.0, Fault(
            f"{source}: orientation",
            f"{source}: orientation {_fmt(q)} is not a unit quaternion (norm {norm:.4g})",
        )
    return yaw_of_quaternion(q), None


def check_stamp(source: str, stamp) -> tuple[float, Fault | None]:
    """A stamp as a float in ``[0, MAX_STAMP]`` s, or the fault that refuses it."""
    try:
        t = float(stamp)
    except (TypeError, ValueError):
        t = math.nan
    if not (math.isfinite(t) and 0.0 <= t <= MAX_STAMP):
        return t, Fault(f"{source}: stamp", f"{source}: stamp {t!r} s is not a time")
    return t, None


def check_frame(source: str, frame: str | None, expected: str | None) -> Fault | None:
    """None when ``frame`` is the expected one (or either is None: not checked)."""
    if frame is None or expected is None or frame == expected:
        return None
    return Fault(f"{source}: frame", f"{source}: frame {frame!r}, expected {expected!r}")


class StampOrder:
    """Strictly increasing stamps of one input (see the module docstring).

    Args:
        source: the input's name, for the faults.
        restart_after: s; stamps that run behind the newest accepted one, in increasing
            order, over this span mean a restarted clock: the guard follows them.
        strict: a repeated stamp is refused (False: accepted, as a clock read twice).
    """

    def __init__(self, source: str, restart_after: float, strict: bool = True) -> None:
        self.source = source
        self.restart_after = restart_after
        self.strict = strict
        self.reset()

    def reset(self) -> None:
        self.last = -math.inf  # s, the newest accepted stamp
        self._behind: tuple[float, float] | None = None  # (first, last) of a run behind it

    def check(self, t: float) -> tuple[Fault | None, Fault | None]:
        """``(refusal, note)`` for a finite stamp ``t`` s: ``refusal`` None means accepted
        (and recorded); ``note`` says the guard followed a restarted clock."""
        if t > self.last or (t == self.last and not self.strict):
            self.last, self._behind = t, None
            return None, None
        run = self._behind
        run = (t, t) if run is None or t <= run[1] else (run[0], t)
        self._behind = run
        if run[1] - run[0] >= self.restart_after:
            old = self.last
            self.last, self._behind = t, None
            return None, Fault(
                f"{self.source}: clock restarted",
                f"{self.source}: stamps restarted at {t:.3f} s (the newest was {old:.3f} s): "
                "following them",
            )
        if t == self.last:
            text = f"{self.source}: stamp {t:.6f} s repeated"
            return Fault(f"{self.source}: repeated stamp", text), None
        text = f"{self.source}: stamp {t:.6f} s is older than the last one ({self.last:.6f} s)"
        return Fault(f"{self.source}: stamp out of order", text), None


class Reporter:
    """Lines for the log and the status topic, once per cause and rate-limited.

    Args:
        period: s of ``clock``; a cause is said again at most this often.
        clock: the time source of the rate limit (monotonic, s).
    """

    def __init__(self, period: float, clock: Callable[[], float]) -> None:
        self.period = period
        self.clock = clock
        self._said: dict[str, float] = {}
        self._lines: list[str] = []
        self._active: str | None = None  # the key of the fault the commands now answer

    def event(self, fault: Fault, prefix: str = "") -> None:
        """Say a fault (a refused message, a note) unless its cause was said within period."""
        now = self.clock()
        last = self._said.get(fault.key)
        if last is None or now - last >= self.period or now < last:
            self._said[fault.key] = now
            self._lines.append(prefix + fault.text)

    def state(self, fault: Fault | None, prefix: str) -> None:
        """The fault the latest command answers (None: flying normally): said when it changes."""
        key = None if fault is None else fault.key
        if key == self._active:
            return
        self._active = key
        if fault is None:
            self.event(Fault("ok", "ok: commands from the controller again"))
        else:
            self.event(fault, prefix)

    def pop(self) -> list[str]:
        """The lines said since the last call (oldest first)."""
        lines, self._lines = self._lines, []
        return lines
