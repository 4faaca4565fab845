"""Replays of a recorded episode, by the file's extension: a 3-D page or a top-down figure.

Both read a saved :class:`~nasfm.sim.episode.Episode` and never run the simulator
(rendering is a consumer, STYLE §12). Every file is written atomically.

- :func:`~.replay_3d.replay_html` (``.html``, ``.htm``): one self-contained interactive
  3-D page (plotly), animated, with the score over time (:mod:`.replay_3d`).
- :func:`~.replay_top_down.top_down_png` (``.png``, ``.pdf``, ``.svg``): a top-down figure
  (matplotlib), the drone's path coloured by the score (:mod:`.replay_top_down`).
- :func:`write_replay`: picks one of them by the file's extension (:func:`replay_writer`).

What both draw alike lives in :mod:`.replay_shared`, the obstacles' geometry in
:mod:`.meshes`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..sim.episode import Episode
from .replay_3d import replay_html
from .replay_top_down import top_down_png

__all__ = ["REPLAY_FORMATS", "replay_writer", "write_replay"]


#: Writer per file extension (lower case).
REPLAY_FORMATS: dict[str, Callable[[Episode, str | os.PathLike[str]], None]] = {
    ".html": replay_html,
    ".htm": replay_html,
    ".png": top_down_png,
    ".pdf": top_down_png,
    ".svg": top_down_png,
}


def replay_writer(
    path: str | os.PathLike[str],
) -> Callable[[Episode, str | os.PathLike[str]], None]:
    """The writer for the extension of ``path`` (see :data:`REPLAY_FORMATS`).

    Raises:
        ValueError: ``"<path>: ..."`` for an extension with no writer.
    """
    path = Path(path)
    writer = REPLAY_FORMATS.get(path.suffix.lower())
    if writer is None:
        ext = path.suffix or "(no extension)"
        raise ValueError(
            f"{path}: cannot write a replay as {ext!r} (use {', '.join(REPLAY_FORMATS)})"
        )
    return writer


def write_replay(ep: Episode, path: str | os.PathLike[str]) -> None:
    """Write a replay, chosen by the extension of ``path`` (see :data:`REPLAY_FORMATS`).

    Raises:
        ValueError: ``"<path>: ..."`` for an extension with no writer.
    """
    replay_writer(path)(ep, path)
