"""``results.json``: what ``nasfm reproduce`` measured, as one typed model.

The pipeline writes it (:func:`save_results`), the report reads it (:func:`load_results`) and
nothing else: every table, figure and sentence of the report comes from these fields (and the
files they name). The file says its format and version; a file of another version is refused
in one line naming it, so a report is never written from fields it does not have.

Episode and summary rows stay open mappings (their columns are the evaluation's,
:data:`nasfm.evaluation.evaluate.ROW_FORMAT`); everything around them is typed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ..io_utils import atomic_write_text
from ..loaders import InputError, read_text, validate

__all__ = ["FORMAT", "VERSION", "Results", "ResultsError", "RunInfo", "Showcase",
           "load_results", "save_results"]  # fmt: skip

FORMAT = "nasfm.results"
VERSION = 1
#: The largest results file read (a full run's is a few MB).
MAX_BYTES = 512 * 2**20

Row = dict[str, Any]


class ResultsError(InputError):
    """A results file that is not one of this version: one line naming the file and field."""


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RunInfo(_Model):
    """How the run was made."""

    quick: bool = Field(description="small counts and few epochs (--quick)")
    seed: int = Field(ge=0, description="seed of the generators and the training")
    epochs: int = Field(gt=0, description="training epochs")
    replays: int = Field(ge=0, description="replay pages written per stage")
    conditions: str = Field(description="what the run flew under (a Conditions label)")


class Showcase(_Model):
    """A showcase episode: the report draws it and makes a replay page of it."""

    stage: str
    row: str
    env: str
    file: str


class Results(_Model):
    """Everything the report shows (module docstring)."""

    format: Literal["nasfm.results"] = FORMAT
    version: Literal[1] = VERSION
    settings: RunInfo
    summary: list[Row] = Field(default_factory=list, description="test summary rows")
    validation: list[Row] = Field(default_factory=list, description="validation summary rows")
    chosen: dict[str, dict[str, str]] = Field(
        default_factory=dict, description="stage -> type -> our row, chosen on validation"
    )
    chosen_by: dict[str, dict[str, dict[str, str]]] = Field(
        default_factory=dict,
        description="stage -> alone | filtered | among -> type -> the row chosen",
    )
    showcase: list[Showcase] = Field(default_factory=list)
    test_envs: dict[str, list[str]] = Field(
        default_factory=dict, description="stage -> its test environments"
    )
    episodes: list[Row] = Field(default_factory=list, description="test episode rows")
    demos: list[Row] = Field(default_factory=list, description="demonstration sets")
    robustness: list[Row] = Field(default_factory=list, description="Table 8.5's rows")
    fresh: list[Row] = Field(
        default_factory=list,
        description="summary rows of the headline's rows on fresh environments (contact rates)",
    )
    real: dict[str, Any] | None = Field(None, description="Table 8.6, or None: skipped")
    learning: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="<kind>-<stage> -> what its learning stage gave"
    )
    timings_s: dict[str, float] = Field(default_factory=dict, description="stage -> wall s")


def save_results(results: Results, path: str | os.PathLike[str]) -> Path:
    """Write ``results`` as JSON, atomically (NaN stays NaN, as Python's JSON writes it)."""
    path = Path(path)
    atomic_write_text(path, json.dumps(results.model_dump(mode="python"), default=float, indent=1))
    return path


def load_results(path: str | os.PathLike[str]) -> Results:
    """Read a results file written by :func:`save_results`.

    Raises:
        ResultsError: not JSON, another format or version, or a field missing or malformed:
            one line naming the file, the field and the reason.
    """
    path = Path(path)
    text = read_text(path, MAX_BYTES, ResultsError)
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ResultsError(f"{path}: not a results file: {exc}") from None
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: (top level): expected a mapping")
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise ResultsError(
            f"{path}: format/version: {data.get('format')!r} version {data.get('version')!r}, "
            f"not {FORMAT!r} version {VERSION}: run nasfm reproduce again into a new folder"
        )
    return validate(Results, data, str(path), ResultsError)
