"""What every command shares: one-line errors and a non-zero exit for bad input."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from .. import config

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


#: ``--flight`` values: the flight models and the presets (the robustness study's and those
#: sensed on board; :data:`nasfm.sim.flight.FLIGHT_MODELS`, :data:`nasfm.sim.conditions.PRESETS`;
#: written out so that ``--help`` does not import the simulator — a test keeps them equal).
FLIGHT_NAMES = ("ideal", "quadrotor", "ardrone", "quadrotor+mocap", "quadrotor+mocap+gusts",
                "ardrone+onboard", "quadrotor+mocap+gusts+seen",
                "ardrone+onboard+seen")  # fmt: skip
#: ``--sensing`` values: the one table an environment file's ``flight.sensing`` reads too.
SENSING_NAMES = tuple(config.SENSING_NAMES)
WIND_NAMES = tuple(m.value for m in config.WindMode)


def _default(value: str, field: str, file: bool) -> str:
    """How an option's help gives its default (``file``: a command that reads an environment
    file, whose ``flight:`` block gives the default field by field)."""
    if file:
        return f"(default: the environment file's flight.{field}, else {value})"
    return f"(default: {value})"


def _choice_option(flag: str, names: tuple[str, ...], help: str) -> Any:
    return typer.Option(None, flag, callback=choice(names), metavar=metavar(names), help=help)


def flight_option(file: bool = False) -> Any:
    return _choice_option("--flight", FLIGHT_NAMES,
                          "flight model (ideal: the thesis's point mass) or a preset that sets "
                          "the sensing, the wind and the latency too (an option given beside "
                          "it overrides its part) " + _default("ideal", "model", file))  # fmt: skip


def sensing_option(file: bool = False) -> Any:
    return _choice_option("--sensing", SENSING_NAMES,
                          "what the controller sees of the drone: exact, mocap (Optitrack-like: "
                          "mm noise, 10 ms, dropouts), onboard (drifting odometry) or "
                          "onboard+camera (the same, the people seen from the drone); +seen: "
                          "the obstacles from the drone's range sensor and the people from "
                          "its camera instead of the map and the truth "
                          + _default("exact", "sensing", file))  # fmt: skip


def wind_option(file: bool = False) -> Any:
    return _choice_option("--wind", WIND_NAMES,
                          "none, steady (2 m/s along +x) or gusts (Dryden turbulence); needs a "
                          "flight model with drag " + _default("none", "wind", file))  # fmt: skip


def latency_option(file: bool = False) -> Any:
    return typer.Option(
        None, "--latency", min=0, max=64,
        help="command latency, control steps "
        + _default("0 with exact sensing, else 1", "latency", file),
    )  # fmt: skip


def conditions_of(
    flight: str | None,
    sensing: str | None,
    wind: str | None,
    latency: int | None,
    env: Any = None,
    env_file: Any = None,
) -> Any:
    """What a command flies (a :class:`~nasfm.sim.conditions.Flown`: the conditions and where
    each part came from): the four options as given over the ``flight:`` block of the
    environment ``env`` read from ``env_file``, field by field. Every command that takes the
    options comes here (:func:`~nasfm.sim.conditions.resolve_conditions`)."""
    from ..sim.conditions import ConditionFlags, resolve_conditions

    flags = ConditionFlags(flight, sensing, wind, latency)
    block = None if env is None else env.flight
    return resolve_conditions(flags, block, None if env_file is None else str(env_file))
