"""``nasfm teleop``: fly the drone yourself in a live view; the episode is recorded (SPEC §12)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from ._common import fail, user_errors

#: How to get the optional dependency of this command.
INSTALL_HINT = "pip install 'nasfm[teleop]'"


@user_errors
def teleop(
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    out: Path = typer.Option(..., "--out", "-o", help="write the episode here (Parquet)"),
    device: str = typer.Option(
        "keyboard", "--device", "-d", help="input device: keyboard or gamepad"
    ),
    max_steps: int | None = typer.Option(
        None, "--max-steps", min=1, help="stop after this many steps (default: the time limit)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
) -> None:
    """Fly the drone with the keyboard or a game pad at 30 Hz; save the episode."""
    from ..episodes.store import episode_summary
    from ..io_utils import check_output
    from ..world.spec import load_env
    from .sim import print_summary, with_seeds

    spec = load_env(env_file)
    check_output(out)
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # keep stdout to our own lines
    try:
        import pygame

        from ..teleop import key_help, run_teleop
    except ImportError as exc:
        if (exc.name or "").partition(".")[0] != "pygame":
            raise
        fail(f"teleoperation needs pygame, which is not installed: {INSTALL_HINT}")
    if not as_json:
        print(f"Flying {env_file} with the {device} (the view follows the companion; up = +y):")
        print("\n".join(key_help(device)))
        print("The red circle is where the companion will be in 1 s.")
    try:
        episode = run_teleop(spec, out, device=device, max_steps=max_steps)
    except pygame.error as exc:
        fail(f"cannot open the teleoperation window: {exc}")
    summary = with_seeds(episode_summary(episode), spec.meta.seed)
    summary["episode_file"] = str(out)
    if as_json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
