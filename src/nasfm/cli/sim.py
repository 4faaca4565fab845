"""``nasfm simulate``: fly one controller in one environment file and record the episode."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from ._common import (
    conditions_of,
    flight_option,
    latency_option,
    sensing_option,
    user_errors,
    wind_option,
)

#: The controllers ``--controller`` takes (nasfm.control.CONTROLLERS; literal so --help is fast).
CONTROLLER_HELP = (
    "controller: follow (fixed offset, no avoidance), straight (the Collision flights), "
    "expert (privileged MPPI planner), expert-sensed (the expert on what the drone senses: "
    "fly it with --sensing ...+seen), asfm or asfm:PARAMS.yaml (Aerial Social Force Model), "
    "each with ,safety=on over the braking safety filter (expert,safety=on), "
    "nasfm:MODEL_DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off][,safety=on] "
    "(the learned controller)"
)
CONTROLLER_NAMES = ("follow", "straight", "expert", "expert-sensed", "asfm", "nasfm")


def print_summary(summary: dict[str, Any]) -> None:
    """One ``key: value`` line per figure (floats to 4 decimals)."""
    for key, value in summary.items():
        print(f"{key:>26}: {value:.4f}" if isinstance(value, float) else f"{key:>26}: {value}")


def with_seeds(summary: dict[str, Any], env_seed: int | None) -> dict[str, Any]:
    """The summary with ``seed`` = the environment's seed and ``controller_seed`` if any."""
    out = dict(summary)
    controller_seed = out.pop("seed", None)
    out["seed"] = env_seed
    if controller_seed is not None:
        out["controller_seed"] = controller_seed
    return out


@user_errors
def simulate(
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    controller: str = typer.Option("follow", "--controller", "-c", help=CONTROLLER_HELP),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the episode here (Parquet)"),
    max_steps: int | None = typer.Option(
        None, "--max-steps", min=1, help="stop after this many steps (default: the time limit)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
    flight: str | None = flight_option(file=True),
    sensing: str | None = sensing_option(file=True),
    wind: str | None = wind_option(file=True),
    latency: int | None = latency_option(file=True),
) -> None:
    """Fly a controller in an environment; print a summary (frames, mean metric, contacts).

    --flight, --sensing, --wind and --latency override the environment file's flight: block
    field by field; the summary's "flown" says where each part came from.
    """
    from ..episodes.store import episode_summary, save_episode
    from ..evaluation.controllers import parse_controller
    from ..io_utils import check_output
    from ..sim.rollout import rollout
    from ..world.spec import load_env

    spec = load_env(env_file)
    flown = conditions_of(flight, sensing, wind, latency, spec, env_file)
    conditions = flown.conditions
    if out is not None:
        check_output(out)
    ctrl = parse_controller(controller).build()
    (episode,) = rollout([spec], ctrl, max_steps=max_steps, conditions=conditions)
    if out is not None:
        save_episode(episode, out)
    summary = with_seeds(episode_summary(episode), spec.meta.seed)
    if not conditions.is_ideal:
        summary["conditions"] = conditions.label
    summary["flown"] = flown.summary
    if out is not None:
        summary["episode_file"] = str(out)
    if as_json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
