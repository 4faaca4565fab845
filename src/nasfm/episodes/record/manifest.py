"""The manifest of a demonstration folder: which episodes exist, checked and updated whole."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from ... import __version__
from ...io_utils import atomic_write_text
from ...sim.conditions import Conditions
from ..lock import folder_lock
from ..store import StoreError, load_episode
from .jobs import RecordJob
from .worker import MANIFEST_NAME, MANIFEST_VERSION, _summary, episode_path


def _check_episode(path: Path, ep, job: RecordJob, index: int, controller_name: str) -> None:
    """Refuse an episode file that belongs to another job (other seed, type or controller)."""
    meta = ep.env.meta
    if (meta.type, meta.index, meta.seed, ep.controller) != (
        job.env_type,
        index,
        job.seed,
        controller_name,
    ):
        raise ValueError(
            f"{path}: holds {meta.type} #{meta.index} of seed {meta.seed} flown by "
            f"{ep.controller!r}, not {job.env_type} #{index} of seed {job.seed} by "
            f"{controller_name!r}: record into another folder, or delete the file"
        )


def _label(data: dict) -> str:
    """The label of conditions as a manifest stores them (the data, if they do not parse)."""
    try:
        return Conditions.model_validate(data).label
    except ValueError:
        return json.dumps(data)


def _scan(
    job: RecordJob, controller_name: str, listed: dict[int, dict]
) -> tuple[dict[int, dict], int]:
    """Summaries of the job's episodes already on disk, and how many files did not load.

    ``listed`` (the manifest's entries) gives each file's ``batch``, which the file lacks.
    """
    done: dict[int, dict] = {}
    corrupt = 0
    for i in job.indices:
        path = episode_path(job.out_dir, job.env_type, i)
        if not path.exists():
            continue
        try:
            ep = load_episode(path)
        except StoreError as exc:
            corrupt += 1
            why = str(exc).splitlines()[0] if str(exc) else "damaged"
            print(f"warning: {why}: recording it again", file=sys.stderr, flush=True)
            continue
        _check_episode(path, ep, job, i, controller_name)
        done[i] = _summary(ep, i, path, listed.get(i, {}).get("batch"))
    return done, corrupt


def _read_manifest(job: RecordJob) -> dict[int, dict]:
    """Episodes listed by an existing manifest of the same set whose files still exist.

    Raises:
        ValueError: the folder's manifest is of another type, seed or controller.
    """
    path = job.out_dir / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
        head = (data["env_type"], data["seed"], data["controller"])
        conditions = data.get("conditions")
        entries = {int(e["index"]): e for e in data["episodes"]}
    except FileNotFoundError:
        return {}  # absent: written from this job
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if path.is_file():
            print(f"warning: {path}: damaged ({exc}): written again from the episode files",
                  file=sys.stderr, flush=True)  # fmt: skip
        return {}  # unreadable: rebuilt from this job
    if head != (job.env_type, job.seed, job.controller_name):
        raise ValueError(
            f"{path}: the folder holds {head[0]} of seed {head[1]} by {head[2]!r}, not "
            f"{job.env_type} of seed {job.seed} by {job.controller_name!r}: "
            "record into another folder"
        )
    if conditions != job.conditions_data:
        theirs = "ideal" if conditions is None else _label(conditions)
        raise ValueError(
            f"{path}: the folder's episodes were flown under {theirs!r}, not "
            f"{job.conditions.label!r}: record into another folder"
        )
    return {i: e for i, e in entries.items() if (job.out_dir / str(e.get("file", ""))).exists()}


def _update_manifest(job: RecordJob, mine: dict[int, dict]) -> dict[int, dict]:
    """Merge ``mine`` into the manifest on disk under the folder lock; return the merged entries.

    Entries other runs wrote meanwhile (other ranges) are kept; ``mine`` wins for its indices.
    """
    with folder_lock(job.out_dir):
        merged = _read_manifest(job) | mine
        _write_manifest(job, merged)
    return merged


def _write_manifest(job: RecordJob, episodes: dict[int, dict]) -> None:
    indices = sorted(episodes)
    data = {
        "manifest_version": MANIFEST_VERSION,
        "nasfm_version": __version__,
        "env_type": job.env_type,
        "seed": job.seed,
        "controller": job.controller_name,
        **({"conditions": job.conditions_data} if job.conditions_data is not None else {}),
        "indices": indices,
        "episodes": [episodes[i] for i in indices],
    }
    atomic_write_text(job.out_dir / MANIFEST_NAME, json.dumps(data, indent=1, allow_nan=False))


def _chunks(indices: Sequence[int], size: int) -> list[tuple[int, ...]]:
    return [tuple(indices[k : k + size]) for k in range(0, len(indices), size)]
