"""The kept experiments still start: each script imports what it uses (public names only) and
parses its command line, and each is indexed in ``docs/experiments/``. (Flying one needs a
full run's folder: the closing notes in ``docs/history.md`` give the commands.)"""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
SCRIPTS = sorted(p.stem for p in EXPERIMENTS.glob("*.py") if p.stem != "dev_envs")


@pytest.fixture(autouse=True)
def _on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # as `python experiments/NAME.py` does


def test_every_experiment_is_indexed_in_the_docs():
    index = (EXPERIMENTS.parent / "docs" / "experiments" / "README.md").read_text()
    assert [s for s in SCRIPTS if f"`{s}.py`" not in index] == []


@pytest.mark.parametrize("name", SCRIPTS)
def test_an_experiment_imports_only_public_names_and_parses_its_command_line(
    name, monkeypatch, capsys
):
    tree = ast.parse((EXPERIMENTS / f"{name}.py").read_text())
    private = [
        f"{node.module}.{a.name}"
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("nasfm")
        for a in node.names
        if a.name.startswith("_")
    ]
    assert private == []
    module = importlib.import_module(name)
    monkeypatch.setattr(sys, "argv", [f"{name}.py", "--help"])
    with pytest.raises(SystemExit) as done:
        module.main()
    assert done.value.code == 0
    assert "usage:" in capsys.readouterr().out
