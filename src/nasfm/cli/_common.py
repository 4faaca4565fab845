"""What every command shares: one-line errors and a non-zero exit for bad input."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer

F = TypeVar("F", bound=Callable[..., Any])

#: Exceptions that mean "the user's input is wrong": shown as one line, exit code 1.
#: ``ValueError`` covers every loader's error (:class:`nasfm.loaders.InputError`);
#: ``OSError`` a file that cannot be read or written (its name and the reason).
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, KeyError)


def fail(message: str, code: int = 1) -> None:
    """Print ``error: message`` on stderr and exit with ``code``."""
    print(f"error: {message}", file=sys.stderr)
    raise typer.Exit(code)


def warn(message: str) -> None:
    """Print ``warning: message`` on stderr."""
    print(f"warning: {message}", file=sys.stderr)


def error_line(exc: BaseException) -> str:
    """One line for a user error: the first line of its message, with the file of an OSError."""
    if isinstance(exc, OSError) and exc.strerror:
        where = exc.filename if exc.filename is not None else ""
        return f"{where}: {exc.strerror}" if where else exc.strerror
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return text.strip().splitlines()[0] if text.strip() else type(exc).__name__


def user_errors(func: F) -> F:
    """Turn the user-input errors a command raises into one line on stderr and exit code 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except USER_ERRORS as exc:
            fail(error_line(exc))
        except MemoryError:
            fail("out of memory: the input asks for more than this machine has")

    return wrapper  # type: ignore[return-value]


def choice(values: tuple[str, ...] | list[str]) -> Callable[[str | None], str | None]:
    """A ``callback`` for a text option that takes one of ``values``, in any letter case.

    Returns the value as spelled in ``values`` (``lab`` -> ``Lab``); anything else is a usage
    error that lists the choices as the rest of the tool spells them (A, B, ..., Lab).
    Pair it with ``metavar=metavar(values)``.
    """

    def callback(value: str | None) -> str | None:
        if value is None:
            return None
        for v in values:
            if v.lower() == value.lower():
                return v
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(values)}")

    return callback


def metavar(values: tuple[str, ...] | list[str]) -> str:
    """``A|B|D|...``: how a choice option's values read in ``--help``."""
    return "|".join(values)


#: ``--flight`` values: the flight models and the robustness study's presets
#: (:data:`nasfm.sim.flight.FLIGHT_MODELS`, :data:`nasfm.sim.conditions.PRESETS`; written
#: out so that ``--help`` does not import the simulator — a test keeps them equal).
FLIGHT_NAMES = ("ideal", "quadrotor", "ardrone", "quadrotor+mocap", "quadrotor+mocap+gusts",
                "ardrone+onboard")  # fmt: skip
SENSING_NAMES = ("exact", "mocap", "onboard", "onboard+camera")
WIND_NAMES = ("none", "steady", "gusts")


def _choice_option(default: str, flag: str, names: tuple[str, ...], help: str) -> Any:
    return typer.Option(default, flag, callback=choice(names), metavar=metavar(names), help=help)


def flight_option() -> Any:
    return _choice_option("ideal", "--flight", FLIGHT_NAMES,
                          "flight model (ideal: the thesis's point mass) or a preset that sets "
                          "the sensing and the wind too")  # fmt: skip


def sensing_option() -> Any:
    return _choice_option("exact", "--sensing", SENSING_NAMES,
                          "what the controller sees of the drone: exact, mocap (Optitrack-like: "
                          "mm noise, 10 ms, dropouts), onboard (drifting odometry) or "
                          "onboard+camera (the same, the people seen from the drone)")  # fmt: skip


def wind_option() -> Any:
    return _choice_option("none", "--wind", WIND_NAMES,
                          "none, steady (2 m/s along +x) or gusts (Dryden turbulence); needs a "
                          "flight model with drag")  # fmt: skip


def latency_option() -> Any:
    return typer.Option(
        None, "--latency", min=0, max=64,
        help="command latency, control steps [default: 0 with exact sensing, else 1]",
    )  # fmt: skip


def conditions_of(flight: str, sensing: str, wind: str, latency: int | None) -> Any:
    """The :class:`~nasfm.sim.conditions.Conditions` the four options name."""
    from ..sim.conditions import parse_conditions

    return parse_conditions(flight, sensing, wind, latency)
