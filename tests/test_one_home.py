"""One source per value: the drone's limits, the control rate and the run sizes each live in
one place (``nasfm.config``), and no other module of the package types them again."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from nasfm.config import A_MAX, CONTROL_RATE, FULL_RUN, QUICK_RUN, V_MAX, SimParams

SRC = Path(__file__).resolve().parents[1] / "src" / "nasfm"
HOME = SRC / "config.py"

#: (what, pattern) of a value typed again outside its home.
RETYPED = {
    "the acceleration or speed limit": re.compile(
        r"\b[av]_?max\w*\s*(?::[^=\n]*)?=\s*(?:Field\(\s*)?3(?:\.0*)?\b|"
        r"\"[av]_max\"\s*,\s*3(?:\.0*)?\b"
    ),
    "the control rate": re.compile(
        r"\b1(?:\.0*)?\s*/\s*30(?:\.0*)?\b|"
        r"\brate\w*\"?\s*(?::[^=\n]*)?[=,]\s*(?:Field\(\s*)?30(?:\.0*)?\b|"
        r"param\(\s*\"rate\"\s*,\s*30"
    ),
    "a quick-run default": re.compile(
        r"\d+\s+if\s+(?:self\.|settings\.)?quick\s+else|"
        r"if\s+(?:self\.|settings\.)?quick\s+else\s+\d+|"
        r"min\(\s*\w+\s*,\s*\d+\s*\)\s+if\s+(?:self\.|settings\.)?quick"
    ),
}


def _code_lines(path: Path):
    """(number, line) of a module's code: comments and docstrings left out (prose may say the
    value; code may not type it)."""
    text = path.read_text()
    prose = set()
    for node in ast.walk(ast.parse(text)):
        is_text = isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
        if is_text and isinstance(node.value.value, str):
            prose.update(range(node.lineno, node.end_lineno + 1))
    for number, line in enumerate(text.splitlines(), 1):
        code = line.split("#", 1)[0]
        if code.strip() and number not in prose:
            yield number, code


@pytest.mark.parametrize("what", sorted(RETYPED))
def test_no_module_types_a_value_that_has_its_home_in_config(what):
    pattern = RETYPED[what]
    found = [
        f"{path.relative_to(SRC)}:{number}: {code.strip()}"
        for path in sorted(SRC.rglob("*.py"))
        if path != HOME
        for number, code in _code_lines(path)
        if pattern.search(code)
    ]
    assert not found, f"{what} typed outside config.py:\n" + "\n".join(found)


def test_the_patterns_find_what_they_are_for():
    """The grep above can fail: each pattern finds the retyped forms it is meant to catch."""
    caught = {
        "the acceleration or speed limit": ("a_max: float = 3.0", 'a_max: float = Field(3.0, gt=0',
                                            "v_max=3.0"),
        "the control rate": ("dt = 1.0 / 30.0", 'rate: float = Field(30.0', 'param("rate", 30.0)'),
        "a quick-run default": ("epochs = 10 if quick else 30", "2 if self.quick else 4",
                                "min(count, 2) if self.quick else count"),
    }  # fmt: skip
    for what, lines in caught.items():
        for line in lines:
            assert RETYPED[what].search(line), (what, line)
    for line in ("a_max: float = A_MAX", "dt = 1.0 / CONTROL_RATE", "x = 30", "tau = 3.0"):
        assert not any(p.search(line) for p in RETYPED.values()), line


def test_the_homes_hold_the_values_the_rest_reads():
    params = SimParams()
    assert (params.a_max, params.v_max, params.dt) == (A_MAX, V_MAX, 1.0 / CONTROL_RATE)
    assert QUICK_RUN.epochs < FULL_RUN.epochs
    assert QUICK_RUN.dagger <= FULL_RUN.dagger <= FULL_RUN.dagger_wide
