"""A rollout under ``ardrone+onboard+seen`` gives the same episode, frame for frame, as the code
that made ``tests/data/sensed_frames.npz`` (the sensed world's speed-ups change no result).

The reference holds one 3-s episode of ASFM in environment ``C`` (seed 1; six people) under
``ardrone+onboard+seen``: the drone's and the people's positions and velocities, the contacts,
and the sensed layer (range hits, detections, tracks; float32); the people's arrays and the
range hits as a digest of their bytes. It was written by

    python -c "import tests.test_sensed_frames as t; t.write_reference()"

from the repository root, before the sensed world's kernels were reworked; rerun it only when
a change of the simulator is meant to change this episode.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from nasfm.control import make_controller
from nasfm.sim.conditions import PRESETS
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate

REFERENCE = Path(__file__).parent / "data" / "sensed_frames.npz"

#: the bulky arrays, kept as a digest of their bytes (the file stays a few KB)
_DIGESTED = ("people_pos", "people_vel", "hits")


def _digest(a: np.ndarray) -> np.ndarray:
    data = np.ascontiguousarray(a)
    text = f"{data.dtype.str}{data.shape}".encode() + data.tobytes()
    return np.frombuffer(hashlib.blake2b(text, digest_size=16).digest(), dtype=np.uint8)


def _episode_arrays() -> dict[str, np.ndarray]:
    spec = generate("C", 1, 0).model_copy(update={"time_limit": 3.0})
    (ep,) = rollout([spec], make_controller("asfm"), conditions=PRESETS["ardrone+onboard+seen"])
    s = ep.sensed
    arrays = {
        "drone_pos": ep.drone_pos, "drone_vel": ep.drone_vel, "people_pos": ep.people_pos,
        "people_vel": ep.people_vel, "contact": ep.contact, "scanned": s.scanned,
        "hits": s.hits.values, "hits_offsets": s.hits.offsets,
        "detections": s.detections.values, "detections_offsets": s.detections.offsets,
        "tracks": s.tracks.values, "tracks_offsets": s.tracks.offsets,
    }  # fmt: skip
    return {k: _digest(v) if k in _DIGESTED else v for k, v in arrays.items()}


def write_reference() -> None:
    """Write the reference (see the module docstring)."""
    np.savez_compressed(REFERENCE, **_episode_arrays())


def test_a_sensed_rollout_gives_the_reference_episode_frame_for_frame():
    ref = np.load(REFERENCE)
    now = _episode_arrays()
    assert sorted(now) == sorted(ref.files)
    assert len(now["drone_pos"]) == 91  # 3 s at 30 Hz, the start included
    assert now["hits_offsets"][-1] > 0 and len(now["tracks"]) > 0  # the layer is not empty
    for name, value in now.items():
        np.testing.assert_array_equal(value, ref[name], err_msg=name)
