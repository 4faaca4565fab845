"""``nasfm simulate``: fly one controller in one environment file and record the episode."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import user_errors


@user_errors
def simulate(
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    controller: str = typer.Option(
        "follow", "--controller", "-c", help="controller: NAME or NAME:ARGUMENT"
    ),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the episode here (Parquet)"),
    max_steps: int | None = typer.Option(
        None, "--max-steps", min=1, help="stop after this many steps (default: the time limit)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
) -> None:
    """Fly a controller in an environment; print a summary (frames, mean metric, contacts)."""
    from ..episodes.store import episode_summary, save_episode
    from ..evaluation.controllers import parse_controller
    from ..sim.rollout import rollout
    from ..world.spec import load_env

    spec = load_env(env_file)
    ctrl = parse_controller(controller).build()
    (episode,) = rollout([spec], ctrl, max_steps=max_steps)
    if out is not None:
        save_episode(episode, out)
    summary = episode_summary(episode)
    if out is not None:
        summary["episode_file"] = str(out)
    if as_json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:>26}: {value:.4f}" if isinstance(value, float) else f"{key:>26}: {value}")
