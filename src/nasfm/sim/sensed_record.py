"""Recording what the drone sensed on board during a rollout: the episode's sensed layer.

:class:`SensedTape` is the rollout's buffer of the on-board perception (:mod:`nasfm.sim.onboard`)
frame by frame, turned into each episode's :class:`~nasfm.sim.episode.SensedLayer`:

* the range scan's returns, at most every :data:`SCAN_RECORD_S` s, on a frame where the scan
  is fresh, placed at the drone's estimated position (the sensed world's drone) with the scan's
  rotation; only those the local memory can keep (at or above its ``ground`` height: the
  floor is known to every obstacle query), rounded to :data:`HIT_RESOLUTION` (below the
  sensor's noise). So ASFM's 47-s episode file in the Lab's room under ``ardrone+onboard+seen``
  grows from 0.19 to 0.37 MB (every return of every scan, unrounded: 1.3 MB);
* every frame, the detector's latest detections and the confirmed tracks the controller is
  shown (the sensed world's people beyond the companion).

Frame ``t`` holds what was sensed in the state of frame ``t`` (the world the controller acted
on); the last frame, where no command was asked for, holds nothing.
"""

from __future__ import annotations

import numpy as np

from .episode import Ragged, SensedLayer
from .onboard import Onboard
from .state import WorldBatch

__all__ = ["HIT_RESOLUTION", "SCAN_RECORD_S", "SensedTape"]

#: s, the least time between two recorded range scans of an environment
SCAN_RECORD_S = 0.5
#: m, the recorded hit points are rounded to this (the range noise is 2 cm by default)
HIT_RESOLUTION = 0.01


class SensedTape:
    """The sensed layers of ``B`` environments over ``frames`` frames (see the module docstring)."""

    def __init__(self, frames: int, B: int) -> None:
        self.frames, self.B = frames, B
        self.scanned = np.zeros((frames, B), dtype=bool)
        # per recorded scan: (frame, environments recorded (B,), ranges (B, R) float32,
        # placed from (B, 3) m, rotation (B, 3, 3), directions (R, 3))
        self._scans: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
        self._scans = []
        self._ground = 0.0  # m, the lowest return recorded (the local memory's ``ground``)
        self._next = np.zeros(B, dtype=np.int64)  # the first step the next scan may be recorded
        self._det: np.ndarray | None = None  # (frames, B, M, 2) float32
        self._det_ok = np.zeros((frames, B, 0), dtype=bool)
        self._trk: np.ndarray | None = None  # (frames, B, Q, 2) float32
        self._trk_ok = np.zeros((frames, B, 0), dtype=bool)

    def record(self, t: int, seen: WorldBatch, onboard: Onboard) -> None:
        """Store what ``onboard`` sensed in frame ``t``; ``seen`` is the sensed world it made."""
        scan = onboard.scan
        if scan is not None:
            fresh = (scan.step == seen.step) & (seen.step >= self._next)
            if fresh.any():
                self._ground = onboard.sensing.memory.ground
                every = max(1, round(SCAN_RECORD_S / seen.dt))
                self._next = np.where(fresh, seen.step + every, self._next)
                self.scanned[t] = fresh
                ranges = scan.ranges.astype(np.float32)
                at = np.asarray(seen.drone_pos, dtype=np.float64).copy()
                self._scans.append((t, fresh, ranges, at, scan.rotation, scan.directions))
        det = onboard.frame  # None unless the people are seen by the camera
        if det is not None:
            self._det, self._det_ok = _put(self._det, self._det_ok, t, det.pos, det.valid)
            pos, mask = seen.people_pos[:, 1:], seen.people_mask[:, 1:]
            self._trk, self._trk_ok = _put(self._trk, self._trk_ok, t, pos, mask)

    def layer(self, b: int, n: int) -> SensedLayer:
        """Environment ``b``'s first ``n`` frames as a sensed layer."""
        hits = [np.empty((0, 3), np.float32) for _ in range(n)]
        for t, which, ranges, at, rot, dirs in self._scans:
            if t < n and which[b]:
                r = ranges[b]
                ok = np.isfinite(r)
                pts = at[b] + (r[ok, None].astype(np.float64) * dirs[ok]) @ rot[b].T
                pts = pts[pts[:, 2] >= self._ground]
                hits[t] = (np.round(pts / HIT_RESOLUTION) * HIT_RESOLUTION).astype(np.float32)
        return SensedLayer(
            scanned=self.scanned[:n, b].copy(),
            hits=Ragged.of(hits, 3),
            detections=_rows(self._det, self._det_ok, b, n),
            tracks=_rows(self._trk, self._trk_ok, b, n),
        )


def _put(buf, ok, t: int, pos, valid) -> tuple[np.ndarray, np.ndarray]:
    """``buf``/``ok`` (made or widened to ``pos``'s slots) with frame ``t`` set."""
    frames, B = ok.shape[:2]
    M = pos.shape[1]
    if buf is None or buf.shape[2] < M:
        wider = np.zeros((frames, B, M, 2), dtype=np.float32)
        wider_ok = np.zeros((frames, B, M), dtype=bool)
        if buf is not None:
            wider[:, :, : buf.shape[2]] = buf
            wider_ok[:, :, : buf.shape[2]] = ok
        buf, ok = wider, wider_ok
    buf[t, :, :M] = pos
    ok[t, :, :M] = valid
    return buf, ok


def _rows(buf, ok, b: int, n: int) -> Ragged:
    """Environment ``b``'s valid points of frames ``0 .. n-1``."""
    if buf is None:
        return Ragged(np.empty((0, 2), np.float32), np.zeros(n + 1, dtype=np.int64))
    mine = ok[:n, b]
    offsets = np.concatenate([[0], np.cumsum(mine.sum(axis=1))]).astype(np.int64)
    return Ragged(buf[:n, b][mine], offsets)
