"""Path-prediction samples from real (and simulated) walkers, split by scene.

A *sample* is one 30 Hz tick ``t`` of one piece with at least ``past`` ticks before it and
``horizon`` ticks after it: its past positions ``pos[t - past .. t]`` and its future positions
``pos[t + 1 .. t + horizon]``, both relative to ``pos[t]`` (m, ground frame). Every predictor is
scored on the same samples. Two input formats are built from them:

- the thesis's (SPEC §6, :func:`nasfm.learn.datasets.increment_windows`): the last ``window``
  (10) per-frame increments along ONE axis -> that axis's displacement at ``t + horizon``
  (x rows of all samples, then y rows);
- the *heading* format (beyond the thesis): the last ``past`` (30, 1 s) ticks in 2-D, every
  ``every``-th one (10 points), relative to the person and rotated into its walking
  direction (the displacement over the last ``window`` ticks points along +x; a person
  standing still keeps the world axes) -> the 2-D displacement at ``t + horizon`` in that
  rotated frame.

Splits are by scene: every sample of a scene is in one split (train 0, val 1, test 2), so
no scene is both trained and tested on.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from ..learn.datasets import (
    PARTS,
    Dataset,
    Kind,
    Source,
    Standardisation,
    path_feature_names,
)
from ..perception.predictor import increment_windows
from .tracks import Recording

__all__ = [
    "HEADING_FEATURES",
    "Samples",
    "build_samples",
    "heading_dataset",
    "heading_frame",
    "split_scenes",
    "thesis_dataset",
]

#: Below this (m over the heading window) a person counts as standing: no rotation.
_STILL_M = 1e-3


def split_scenes(
    scenes: Iterable[str],
    val: Sequence[str] | None = None,
    test: Sequence[str] | None = None,
    seed: int = 0,
) -> dict[str, str]:
    """Assign every scene to ``"train"``, ``"val"`` or ``"test"``; no scene in two.

    Args:
        scenes: the scene names (repeats are fine).
        val, test: the scenes of those splits; default: drawn by a seeded permutation of
            the sorted scenes, a third (at least one) for test, a sixth (at least one) for val.
        seed: seed of the draw.

    Raises:
        ValueError: a named scene that is not present, a scene named twice, or fewer than
            three scenes (train, val and test each need one).
    """
    names = sorted(set(scenes))
    if val is None and test is None:
        if len(names) < 3:
            raise ValueError(f"{len(names)} scene(s): a split by scene needs at least 3")
        order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
        n_test = max(1, round(len(names) / 3))
        n_val = max(1, round(len(names) / 6))
        test, val = order[:n_test], order[n_test : n_test + n_val]
    val, test = list(val or []), list(test or [])
    for s in (*val, *test):
        if s not in names:
            raise ValueError(f"scene {s!r} is not in the data (scenes: {', '.join(names)})")
    both = set(val) & set(test)
    if both:
        raise ValueError(f"scene {sorted(both)[0]!r} is in both val and test")
    out = {s: "train" for s in names}
    out.update({s: "val" for s in val})
    out.update({s: "test" for s in test})
    if "train" not in out.values():
        raise ValueError("no scene left for training")
    return out


@dataclasses.dataclass(frozen=True)
class Samples:
    """Prediction samples (see the module notes).

    Attributes:
        scene: (n,) str, the scene of each sample.
        past: (n, past + 1, 2) m, positions ``t - past .. t`` minus ``pos[t]`` (last row 0).
        future: (n, horizon, 2) m, positions ``t + 1 .. t + horizon`` minus ``pos[t]``.
        thesis_x: (n, window, 2) m, the increments of the last ``window`` ticks, per axis.
    """

    scene: np.ndarray
    past: np.ndarray
    future: np.ndarray
    thesis_x: np.ndarray

    @property
    def count(self) -> int:
        return int(self.scene.shape[0])

    def take(self, mask: np.ndarray) -> Samples:
        return Samples(self.scene[mask], self.past[mask], self.future[mask], self.thesis_x[mask])

    @staticmethod
    def concat(parts: Sequence[Samples]) -> Samples:
        return Samples(*(np.concatenate([getattr(p, f.name) for p in parts])
                         for f in dataclasses.fields(Samples)))  # fmt: skip


def build_samples(
    tracks: Iterable[tuple[str, np.ndarray]],
    window: int = 10,
    past: int = 30,
    horizon: int = 30,
    stride: int = 1,
) -> Samples:
    """Samples of every ``stride``-th eligible tick of each track.

    Args:
        tracks: ``(scene, xy)`` pairs, xy (T, 2) m at 30 Hz, one contiguous piece each.
        window: increments of the thesis's input (10).
        past: ticks of history kept (≥ window; 30 = 1 s).
        horizon: ticks ahead of the target (30 = 1 s).
        stride: keep ticks ``past, past + stride, ...``.
    """
    if past < window:
        raise ValueError(f"past ({past}) must be ≥ window ({window})")
    scenes, pasts, futures, incs = [], [], [], []
    for scene, xy in tracks:  # one iteration per piece, batched inside
        xy = np.asarray(xy, dtype=np.float64)
        n = xy.shape[0] - past - horizon
        if n <= 0:
            continue
        t = np.arange(past, past + n, stride)
        win = np.lib.stride_tricks.sliding_window_view(xy, past + horizon + 1, axis=0)
        win = win[t - past].transpose(0, 2, 1) - xy[t][:, None, :]  # (m, past+horizon+1, 2)
        inc = np.stack([increment_windows(xy[:, a], window)[t - window] for a in range(2)], -1)
        scenes.append(np.full(t.size, scene, dtype=object))
        pasts.append(win[:, : past + 1])
        futures.append(win[:, past + 1 :])
        incs.append(inc)
    if not scenes:
        return Samples(
            np.zeros(0, dtype=object), np.zeros((0, past + 1, 2)), np.zeros((0, horizon, 2)),
            np.zeros((0, window, 2)),
        )  # fmt: skip
    return Samples(*(np.concatenate(a) for a in (scenes, pasts, futures, incs)))


def recording_tracks(recordings: Iterable[Recording]) -> list[tuple[str, np.ndarray]]:
    """``(scene, xy)`` of every piece of the recordings."""
    return [(r.scene, xy) for r in recordings for xy in r.piece_xy()]


# ----------------------------------------------------------------------------- formats


def thesis_xy(samples: Samples, window: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's rows: X (2n, window) m increments, Y (2n, 1) m; x rows then y rows.

    ``window``: increments per row (default: the samples' ``thesis_x``, 10; up to ``past``).
    """
    inc = samples.thesis_x
    if window is not None and window != inc.shape[1]:
        inc = np.diff(samples.past[:, -window - 1 :], axis=1)
    X = np.concatenate([inc[:, :, 0], inc[:, :, 1]])
    Y = np.concatenate([samples.future[:, -1, 0], samples.future[:, -1, 1]])[:, None]
    return X, Y


def heading_frame(samples: Samples, window: int = 10) -> np.ndarray:
    """(n, 2, 2) rotations world -> heading frame (+x along the last ``window`` ticks' motion)."""
    d = -samples.past[:, -1 - window]  # pos[t] - pos[t - window]
    norm = np.linalg.norm(d, axis=1)
    still = norm < _STILL_M
    c = np.where(still, 1.0, d[:, 0] / np.where(still, 1.0, norm))
    s = np.where(still, 0.0, d[:, 1] / np.where(still, 1.0, norm))
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], axis=1)


def heading_x(samples: Samples, every: int = 3, window: int = 10) -> np.ndarray:
    """(n, 2 * past / every) m: past points (oldest first, the current one left out), rotated."""
    R = heading_frame(samples, window)
    pts = samples.past[:, :-1][:, ::-1][:, ::every][:, ::-1]  # every-th tick back from t-1
    return np.einsum("nij,nkj->nki", R, pts).reshape(samples.count, -1)


def heading_y(samples: Samples, window: int = 10) -> np.ndarray:
    """(n, 2) m: the displacement ``horizon`` ahead in the heading frame."""
    return np.einsum("nij,nj->ni", heading_frame(samples, window), samples.future[:, -1])


def heading_names(samples: Samples, every: int = 3) -> tuple[str, ...]:
    k = -(-(samples.past.shape[1] - 1) // every)  # the points heading_x keeps
    return tuple(f"{a}_{i}" for i in range(k, 0, -1) for a in ("u", "v"))


HEADING_FEATURES = "heading"


# ----------------------------------------------------------------------------- datasets


def _dataset(
    stage: str,
    layout: str,
    names: tuple[str, ...],
    targets: tuple[str, ...],
    X: np.ndarray,
    Y: np.ndarray,
    scene: np.ndarray,
    scene_split: Mapping[str, str],
    info: dict,
) -> Dataset:
    """A predictor :class:`Dataset` whose split and sources are the scenes."""
    order = sorted(scene_split)
    index = {s: i for i, s in enumerate(order)}
    source = np.array([index[s] for s in scene], dtype=np.int32)
    codes = np.array([PARTS.index(scene_split[s]) for s in order], dtype=np.int8)
    split = codes[source] if source.size else np.zeros(0, np.int8)
    train = split == 0
    sources = tuple(
        Source(
            s,
            hashlib.sha256(np.ascontiguousarray(X[source == i]).tobytes()).hexdigest(),
            "sim" if s.startswith("sim") else "real",
            i,
            scene_split[s],
            0,
            int(np.count_nonzero(source == i)),
        )
        for i, s in enumerate(order)
    )
    return Dataset(
        kind=Kind.PREDICTOR,
        stage=stage,
        layout=layout,
        feature_names=names,
        target_names=targets,
        X=X.astype(np.float64),
        Y=Y.astype(np.float64),
        split=split,
        source=source,
        standardisation=Standardisation.fit(X[train], Y[train]),
        sources=sources,
        info={"scenes": dict(scene_split), **info},
    )


def thesis_dataset(
    samples: Samples,
    scene_split: Mapping[str, str],
    stage: str = "real",
    horizon: int = 30,
    window: int | None = None,
    mirror: bool = True,
) -> Dataset:
    """The thesis-format dataset (``predictor`` kind, usable by the learned controller).

    ``window`` > 10 gives the same format over a longer history (e.g. 30 increments, 1 s),
    which the controller's predictor loads too (it reads the window from the model).
    ``mirror`` adds every row negated (the walk mirrored), so that the model learns no
    preferred direction of the training scenes (their paths' layout) but how people walk.
    """
    X, Y = thesis_xy(samples, window)
    window = X.shape[1]
    scene = np.concatenate([samples.scene, samples.scene])
    if mirror:  # a walk mirrored along an axis is a walk: no direction of a scene is learned
        X, Y, scene = np.concatenate([X, -X]), np.concatenate([Y, -Y]), np.tile(scene, 2)
    info = {"window": window, "horizon_frames": horizon}
    names = path_feature_names(window)
    return _dataset(
        stage, "increments", names, (f"disp_{horizon}",), X, Y, scene, scene_split, info
    )


def heading_dataset(
    samples: Samples,
    scene_split: Mapping[str, str],
    stage: str = "real-heading",
    every: int = 3,
    horizon: int = 30,
    mirror: bool = True,
) -> Dataset:
    """The heading-format dataset: past points in the walking frame -> 2-D displacement."""
    X, Y = heading_x(samples, every), heading_y(samples)
    scene = samples.scene
    if mirror:  # mirrored about the walking direction: v -> -v
        flip = np.tile([1.0, -1.0], X.shape[1] // 2)
        X, Y = np.concatenate([X, X * flip]), np.concatenate([Y, Y * [1.0, -1.0]])
        scene = np.tile(scene, 2)
    info = {"every": every, "past": samples.past.shape[1] - 1, "horizon_frames": horizon}
    targets = (f"du_{horizon}", f"dv_{horizon}")
    names = heading_names(samples, every)
    return _dataset(stage, HEADING_FEATURES, names, targets, X, Y, scene, scene_split, info)
