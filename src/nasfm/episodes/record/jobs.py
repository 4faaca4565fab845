"""What a recording run is asked to do (jobs) and what it did (summaries)."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ...sim.conditions import IDEAL, Conditions
from ...world.generate import DEFAULT_COUNTS, ENV_TYPE_NAMES
from .worker import default_controller

# ----------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class RecordJob:
    """Environments ``start .. start + count - 1`` of a type, flown by a controller into a folder.

    ``controller`` None means the type's default (:func:`default_controller`);
    ``conditions`` the flight model, sensing and wind flown under (default: ideal).
    """

    env_type: str
    count: int
    seed: int
    out_dir: Path
    controller: str | None = None
    start: int = 0
    conditions: Conditions = IDEAL

    def __post_init__(self) -> None:
        if self.env_type not in ENV_TYPE_NAMES:
            known = ", ".join(ENV_TYPE_NAMES)
            raise ValueError(f"unknown environment type {self.env_type!r}: use one of {known}")
        if self.count < 1:
            raise ValueError(f"count must be ≥ 1, got {self.count}")
        if self.start < 0 or self.seed < 0:
            raise ValueError(f"start ({self.start}) and seed ({self.seed}) must be ≥ 0")
        object.__setattr__(self, "out_dir", Path(self.out_dir))

    @property
    def controller_name(self) -> str:
        """The controller spec used: the one given or the type's default."""
        return self.controller or default_controller(self.env_type)

    @property
    def conditions_data(self) -> dict[str, Any] | None:
        """The conditions as JSON data (None when ideal: manifests of ideal sets omit them)."""
        return None if self.conditions.is_ideal else self.conditions.model_dump(mode="json")

    @property
    def indices(self) -> range:
        return range(self.start, self.start + self.count)


@dataclass(frozen=True)
class RecordSummary:
    """What a job did, and figures over every episode of the job (recorded now or before).

    Attributes:
        env_type, seed, controller, out_dir: the job; ``conditions`` its label.
        episodes: episodes of the job, ``recorded + skipped``.
        recorded: episodes flown by this run (``corrupt`` of them replaced bad files).
        skipped: episodes whose file existed and loaded.
        corrupt: files that existed but did not load, recorded again.
        frames: frames of all the job's episodes; ``frames_recorded``: of those flown now.
        mean_metric: mean over episodes of each episode's mean proxemic score (SPEC §8).
        contacts: contact onsets, summed over episodes.
        outcomes: episodes per outcome name.
        wall_s: wall time of the whole call, s (shared by every job of one call).
        worker_s: wall time the workers spent on this job's chunks, s (sum over chunks).
    """

    env_type: str
    seed: int
    controller: str
    out_dir: str
    episodes: int
    recorded: int
    skipped: int
    corrupt: int
    frames: int
    frames_recorded: int
    mean_metric: float | None
    contacts: int
    outcomes: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    worker_s: float = 0.0
    conditions: str = "ideal"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def thesis_jobs(
    out_dir: str | os.PathLike[str],
    seed: int,
    count: int | None = None,
    conditions: Conditions = IDEAL,
) -> list[RecordJob]:
    """The whole thesis set (SPEC §3): every type into ``<out_dir>/<TYPE>``, default controllers.

    Args:
        out_dir: the parent folder.
        seed: seed of every type's set.
        count: at most this many environments of each type (default: the SPEC §3 counts).
        conditions: flown under these (default: ideal).
    """
    out = Path(out_dir)
    return [
        RecordJob(t, n if count is None else min(n, count), seed, out / t, conditions=conditions)
        for t, n in DEFAULT_COUNTS.items()
    ]
