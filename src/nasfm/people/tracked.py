"""What the tracker's estimate gives the path predictor: recorded walkers seen by a camera.

Each recorded piece is seen as the on-board detector would see it at ``range_m`` from the drone
(:class:`~nasfm.sim.people_detector.DetectorParams`: frames at its ``rate``, each one missed with
``1 - detection_probability``, position noise of std ``sigma_at(range_m)`` per axis, no false
positives: the walker alone), and the constant-velocity Kalman tracker
(:mod:`nasfm.sim.tracker`) follows it, all pieces in one batch. From the tick its track is
confirmed, the predictors read the tracker's positions where they read the recording's before,
and are scored on the *true* position 1 s ahead (``future`` relative to the estimate). The
same ticks of the exact recording are the reference: :func:`tracked_scores` gives both, per
scene, and the ratio. ``kalman`` is the tracker's own velocity kept for 1 s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._threads import MIN_PARALLEL_ITEMS
from ..sim.people_detector import DetectorParams, detection_probability
from ..sim.tracker import TrackerParams, track_step, tracker_initial
from .paths import Samples, build_samples
from .predictors import Predictor, score
from .tracks import RATE_HZ

__all__ = ["KALMAN", "track_pieces", "tracked_samples", "tracked_scores", "tracked_table"]

KALMAN = "kalman"
_DT = 1.0 / RATE_HZ  # s, the recordings' clock


class _Frame:
    """One detector frame, the walker alone (the fields a tracker reads)."""

    def __init__(self, pos: np.ndarray, sigma: np.ndarray, valid: np.ndarray) -> None:
        self.pos, self.sigma, self.valid = pos, sigma, valid


def track_pieces(
    pieces: Sequence[np.ndarray],
    detector: DetectorParams = DetectorParams(),
    tracker: TrackerParams = TrackerParams(),
    range_m: float = 3.0,
    seed: int = 0,
    chunk: int = MIN_PARALLEL_ITEMS - 1,
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """The tracker's positions and velocities along every piece (xy (T, 2) m at 30 Hz).

    Pieces of similar length are tracked together, ``chunk`` at a time (the batch runs as
    long as its longest piece; below :data:`~nasfm._threads.MIN_PARALLEL_ITEMS` the kernel
    runs on this thread: on 2 busy cores several times faster than waking threads each tick).

    Returns:
        ``(pos, vel, start)``: per piece (T, 2) m and m/s, NaN before the walker's track is
        confirmed; ``start`` (n,) the first confirmed tick (T where never).
    """
    lengths = np.array([p.shape[0] for p in pieces])
    order = np.argsort(lengths, kind="stable")
    rng = np.random.default_rng(seed)
    out_p: list[np.ndarray] = [np.zeros((0, 2))] * len(pieces)
    out_v = list(out_p)
    for k in range(0, len(pieces), chunk):  # a few batches of similar length
        idx = order[k : k + chunk]
        pos, vel = _track_batch([pieces[i] for i in idx], detector, tracker, range_m, rng)
        for j, i in enumerate(idx):
            out_p[i], out_v[i] = pos[j, : lengths[i]], vel[j, : lengths[i]]
    start = np.array([int(np.argmax(~np.isnan(q[:, 0]))) if (~np.isnan(q[:, 0])).any()
                      else q.shape[0] for q in out_p])  # fmt: skip
    return out_p, out_v, start


def _track_batch(
    pieces: Sequence[np.ndarray],
    detector: DetectorParams,
    tracker: TrackerParams,
    range_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """(n, T, 2) positions and velocities of one batch of pieces, padded with NaN."""
    n = len(pieces)
    lengths = np.array([p.shape[0] for p in pieces])
    every = max(1, round(1.0 / (detector.rate * _DT)))
    sigma = float(detector.sigma_at(range_m))
    p_detect = float(detection_probability(detector, np.array([range_m]))[0])
    state = tracker_initial(tracker, n)
    pos = np.full((n, lengths.max(), 2), np.nan)
    vel = np.full_like(pos, np.nan)
    truth = np.zeros_like(pos)  # the pieces padded to the longest
    for i, piece in enumerate(pieces):  # one copy per piece
        truth[i, : lengths[i]] = piece
    rows = np.arange(n)
    for t in range(int(lengths.max())):  # the loop over time is the caller's (tracker notes)
        live = t < lengths
        seen = live & (rng.random(n) < p_detect)
        z = truth[:, t : t + 1] + rng.normal(0.0, sigma, (n, 1, 2))
        frame = _Frame(z, np.full((n, 1), sigma), seen[:, None])
        state = track_step(tracker, state, frame, _DT, fresh=np.full(n, t % every == 0))
        p, v, mask = state.people()
        best = np.argmax(np.where(mask, state.hits, -1), axis=1)  # the walker's track
        ok = mask[rows, best] & live
        pos[ok, t] = p[ok, best[ok]]
        vel[ok, t] = v[ok, best[ok]]
    return pos, vel


def tracked_samples(
    tracks: Sequence[tuple[str, np.ndarray]], stride: int = 3, **kwargs: Any
) -> tuple[Samples, Samples, np.ndarray]:
    """``(exact, tracked, kalman)`` samples of the same ticks (from each track's confirmation).

    ``tracked``: inputs from the tracker's positions, futures the true positions relative to
    the estimate now; ``kalman``: (n, 2) m, the tracker's velocity now times 1 s. Pieces
    whose track is lost and found again are cut at the first gap.
    """
    pos, vel, start = track_pieces([xy for _, xy in tracks], **kwargs)
    exact, est, kal = [], [], []
    for (scene, xy), p, v, t0 in zip(tracks, pos, vel, start, strict=True):
        gap = np.flatnonzero(np.isnan(p[t0:, 0]))
        t1 = t0 + (gap[0] if gap.size else p.shape[0] - t0)
        true, e = xy[t0:t1], p[t0:t1]
        a, b = build_samples([(scene, true)], stride=stride), build_samples([(scene, e)])
        if not a.count:
            continue
        t = np.arange(30, 30 + true.shape[0] - 60, stride)  # build_samples's ticks
        b = b.take(t - 30)
        off = (true[t] - e[t])[:, None, :]
        est.append(Samples(b.scene, b.past, a.future + off, b.thesis_x))
        exact.append(a)
        kal.append(v[t0:t1][t] * (30 * _DT))
    if not exact:
        raise ValueError("no piece is long enough once tracked")
    return Samples.concat(exact), Samples.concat(est), np.concatenate(kal)


def tracked_scores(
    tracks: Sequence[tuple[str, np.ndarray]],
    predictors: Sequence[Predictor],
    stride: int = 3,
    **kwargs: Any,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{scene or "all": {predictor: {exact_mse, tracked_mse, ratio}}}`` (m², ratio tracked /
    exact); ``kalman`` has the tracker's velocity as ``tracked`` and cv on the exact track as
    ``exact``. The first predictor is the cv the ``kalman`` row is compared with."""
    exact, est, kal = tracked_samples(tracks, stride, **kwargs)
    out: dict[str, dict[str, dict[str, float]]] = {}
    scenes = sorted(set(exact.scene.tolist()))
    for scene, m in [*((s, exact.scene == s) for s in scenes), ("all", slice(None))]:
        a, b = exact.take(m), est.take(m)
        rows = {}
        for p in predictors:
            ea, eb = score(p.predict(a), a)["mse"], score(p.predict(b), b)["mse"]
            rows[p.name] = {"exact_mse": ea, "tracked_mse": eb, "ratio": eb / ea}
        ek = score(kal[m], b)["mse"]
        e0 = rows[predictors[0].name]["exact_mse"]
        rows[KALMAN] = {"exact_mse": e0, "tracked_mse": ek, "ratio": ek / e0, "samples": a.count}
        out[scene] = rows
    return out


def tracked_table(scores: dict[str, dict[str, dict[str, float]]], note: str) -> list[str]:
    """Markdown of :func:`tracked_scores`."""
    lines = ["### The tracker's estimate as the predictor's input", "", note, "",
             "| scene | predictor | MSE on the exact track m² | on the tracker's m² | ratio |",
             "|---|---|---:|---:|---:|"]  # fmt: skip
    for scene, rows in scores.items():
        for name, r in rows.items():
            lines.append(f"| {scene} | {name} | {r['exact_mse']:.4f} | {r['tracked_mse']:.4f} "
                         f"| {r['ratio']:.3f} |")  # fmt: skip
    return [*lines, ""]
