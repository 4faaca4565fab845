"""``nasfm replay EP.parquet --out page.html``: a replay of a recorded episode.

The output format follows the extension of ``--out``: ``.html`` gives the
interactive 3-D page, ``.png``/``.pdf``/``.svg`` the top-down figure. An episode flown
under on-board sensing (``nasfm simulate --sensing ...+seen --out``) also shows what the
drone sensed: its range returns, detections and tracks (a button hides them on the page).
"""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import fail, user_errors

__all__ = ["replay"]


@user_errors
def replay(
    episode: Path = typer.Argument(..., help="Episode file (.parquet) written by nasfm."),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Replay to write: .html (3-D page) or .png/.pdf/.svg (top-down)."
    ),
) -> None:
    """Write a replay of a recorded episode: an interactive 3-D page or a top-down figure.

    Flown under on-board sensing (--sensing ...+seen), it also shows what the drone sensed.
    """
    # imported here so that `nasfm --help` does not pay for plotly and matplotlib
    from ..episodes.store import load_episode
    from ..io_utils import check_output
    from ..report.replay import replay_writer

    writer = replay_writer(out)  # a ValueError for an extension with no writer
    check_output(out)
    ep = load_episode(episode)  # a StoreError (ValueError) for a bad file
    try:
        writer(ep, out)
    except OSError as exc:
        fail(f"{out}: cannot write: {exc.strerror or exc}")
    typer.echo(f"wrote {out}")
