"""Every ``nasfm`` command the README shows exists, with every option it is shown with.

The README's code blocks are read as a user reads them; each ``nasfm`` line's command path is
asked for its ``--help`` and each ``--option`` on the line must be one the command takes.
(What the commands then do is tested where each is implemented.)
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from nasfm.cli import app

README = Path(__file__).resolve().parents[1] / "README.md"


def _commands() -> list[str]:
    """The ``nasfm ...`` lines of the README's bash blocks (continuations joined)."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    text = "\n".join(blocks).replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        for part in re.split(r"&&|&|;", line.split("#", 1)[0]):
            words = part.strip().split()
            if words and words[0] == "nasfm":
                out.append(" ".join(words))
    return out


COMMANDS = _commands()


def test_the_readme_shows_the_main_commands():
    shown = {" ".join(c.split()[:2]) for c in COMMANDS}
    for command in ("nasfm reproduce", "nasfm simulate", "nasfm ros2", "nasfm export",
                    "nasfm import", "nasfm bench", "nasfm people", "nasfm env"):  # fmt: skip
        assert command in shown


def _path_and_options(line: str) -> tuple[list[str], list[str]]:
    words = shlex.split(line)[1:]
    words = words[: words.index("--ros-args")] if "--ros-args" in words else words
    path = []
    for w in words:
        if w.startswith("-") or "/" in w or "." in w or "=" in w:
            break
        path.append(w)
    options = [w.split("=", 1)[0] for w in words if w.startswith("--") and w != "--help"]
    return path, options


@pytest.mark.parametrize("line", COMMANDS)
def test_a_readme_command_exists_with_its_options(line):
    path, options = _path_and_options(line)
    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=400)
    assert result.exit_code == 0, f"{line}: {result.output}"
    help_text = re.sub(r"\s+", " ", result.output)
    missing = [o for o in options if o not in help_text]
    assert missing == [], f"{line}: {' '.join(path)} takes no {missing}"
