"""Building datasets from episodes: policy, path-predictor and collision samples, by trajectory."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...config import FeatureParams
from ...episodes.store import load_episode
from ...io_utils import file_sha256
from ...perception.features import (
    LAYOUTS,
    episode_features,
    episode_world,
    obstacle_force,
)
from ...perception.predictor import ConstantVelocityPredictor, PathPredictor, increment_windows
from ...sim.episode import Episode
from ...sim.state import Contact, Outcome, take
from ...stages import ModelKind as Kind
from ...stages import get_stage, policy_stage
from ...world.splits import split_indices
from .records import (
    COLLISION_FEATURES,
    COLLISION_LAYOUT,
    PARTS,
    PATH_LAYOUT,
    POLICY_TARGETS,
    Dataset,
    Source,
    Standardisation,
    episode_sha256,
    path_feature_names,
)

# ----------------------------------------------------------------------------- common building


EpisodeLike = Episode | str | os.PathLike[str]


def _load(items: Iterable[EpisodeLike]) -> list[tuple[Episode, str, str]]:
    """``(episode, name, sha256)`` of each episode or episode file, in order."""
    out = []
    for item in items:
        if isinstance(item, Episode):
            name = item.env.meta.name or f"{item.env.env_type}-{item.env.meta.index}"
            out.append((item, name, episode_sha256(item)))
        else:
            path = Path(item)
            out.append((load_episode(path), str(path), file_sha256(path)))
    if not out:
        raise ValueError("no episodes given")
    return out


def _split_of(ep: Episode, name: str, types: tuple[str, ...]) -> tuple[str, int]:
    """The split (name, code) holding the episode's environment index."""
    env_type, index = ep.env.meta.type, ep.env.meta.index
    if env_type not in types:
        raise ValueError(f"{name}: environment type {env_type!r}, expected {' or '.join(types)}")
    if index is None:
        raise ValueError(f"{name}: environment has no meta.index, so it belongs to no split")
    for code, part in enumerate(PARTS):
        if index in split_indices(env_type, part):
            return part, code
    raise ValueError(f"{name}: index {index} of type {env_type} lies in no split (SPEC §3)")


def _assemble(
    kind: Kind,
    stage: str,
    layout: str,
    feature_names: tuple[str, ...],
    target_names: tuple[str, ...],
    loaded: list[tuple[Episode, str, str]],
    per_episode: Sequence[tuple[np.ndarray, np.ndarray]],
    predictor: dict[str, Any] | None,
    info: dict[str, Any],
) -> Dataset:
    """Stack per-episode samples, assign splits by trajectory, standardise from train."""
    types = get_stage(stage).train_types
    seen: dict[tuple[str, int], str] = {}
    sources, xs, ys, splits, src = [], [], [], [], []
    for k, ((ep, name, sha), (x, y)) in enumerate(zip(loaded, per_episode, strict=True)):
        part, code = _split_of(ep, name, types)
        key = (ep.env.meta.type, int(ep.env.meta.index))
        if key in seen:
            raise ValueError(f"{name}: the same environment ({key[0]} {key[1]}) as {seen[key]}")
        seen[key] = name
        sources.append(Source(name, sha, key[0], key[1], part, ep.frames, int(x.shape[0])))
        xs.append(x)
        ys.append(y)
        splits.append(np.full(x.shape[0], code, dtype=np.int8))
        src.append(np.full(x.shape[0], k, dtype=np.int32))
    X = np.concatenate(xs).astype(np.float64)
    Y = np.concatenate(ys).astype(np.float64)
    split = np.concatenate(splits)
    train = split == 0
    std = Standardisation.fit(X[train], Y[train], standardise_y=kind is not Kind.COLLISION)
    return Dataset(
        kind=kind,
        stage=stage,
        layout=layout,
        feature_names=feature_names,
        target_names=target_names,
        X=X,
        Y=Y,
        split=split,
        source=np.concatenate(src),
        standardisation=std,
        sources=tuple(sources),
        predictor=predictor,
        info=info,
    )


# ----------------------------------------------------------------------------- policy


def _describe_predictor(predictor: Any) -> dict[str, Any]:
    if isinstance(predictor, ConstantVelocityPredictor):
        return {"name": "constant-velocity", "horizon_s": predictor.horizon}
    describe = getattr(predictor, "describe", None)
    if callable(describe):
        return dict(describe())
    return {"name": type(predictor).__name__}


def _predicted_track(predictor: PathPredictor, ep: Episode) -> np.ndarray:
    """(T, 2) m, the predictor's output at every frame of a recording, as in closed loop."""
    track = getattr(predictor, "predict_track", None)
    if callable(track):
        return np.asarray(track(ep.companion_pos, ep.companion_vel), dtype=np.float64)
    # Generic protocol: one frame at a time, in order, B = 1.
    world = episode_world(ep)
    predictor.reset(take(world, [0]))
    out = np.empty((ep.frames, 2))
    for t in range(ep.frames):
        out[t] = np.asarray(predictor.predict(take(world, [t])), dtype=np.float64)[0]
    return out


def build_policy_dataset(
    stage: str,
    episodes: Iterable[EpisodeLike],
    predictor: PathPredictor | None = None,
    params: FeatureParams = FeatureParams(),
    layout: str | None = None,
) -> Dataset:
    """The policy dataset of a stage (SPEC §5, §9): features -> commanded acceleration.

    Args:
        stage: ``"AB"``, ``"D"``, ``"KL"`` or ``"Lab"``.
        episodes: the expert's episodes (objects or ``.parquet`` files) of the stage's types.
        predictor: feeds ``f_g``: ``None`` (constant velocity, ``params.horizon`` ahead) or a
            :class:`~nasfm.perception.predictor.PathPredictor` (a trained one:
            :func:`nasfm.learn.modelset.load_path_predictor`).
        params: the force parameters.
        layout: a feature layout other than the stage's (e.g. ``"full+bystanders"``).

    Returns:
        X (N, 13 | 15) in the stage's layout, Y (N, 3) m/s², frames ``0 .. T-2`` of each episode.

    Raises:
        ValueError: unknown stage, an episode of another type, without an index, outside
            the splits, or the same environment twice; :class:`~nasfm.episodes.store.StoreError`
            for an unreadable episode file.
    """
    layout = layout or policy_stage(stage).layout
    if predictor is None:
        predictor = ConstantVelocityPredictor(params.horizon)
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        T = ep.frames - 1
        predicted = _predicted_track(predictor, ep)
        X = episode_features(ep, layout, predicted, params)
        samples.append((X[:T], np.asarray(ep.drone_acc[:T], dtype=np.float64)))
    return _assemble(
        Kind.POLICY,
        stage,
        layout,
        tuple(LAYOUTS[layout]),
        POLICY_TARGETS,
        loaded,
        samples,
        _describe_predictor(predictor),
        {"features": params.model_dump()},
    )


# ----------------------------------------------------------------------------- path predictor


def build_path_dataset(
    episodes: Iterable[EpisodeLike], window: int = 10, horizon_frames: int = 30
) -> Dataset:
    """The human path predictor's dataset (SPEC §6, thesis 5.1.1).

    For each trajectory and each axis (x, then y), frame ``t`` (``window <= t <= T - 1 -
    horizon_frames``) gives one sample: X = the ``window`` increments ending at ``t``, Y =
    ``pos[t + horizon_frames] - pos[t]``. Windows never cross two trajectories.

    Args:
        episodes: ``Paths`` episodes (objects or files).
        window: increments per input (10).
        horizon_frames: frames ahead of the target (30 = 1 s at 30 Hz).

    Returns:
        X (N, window) m, Y (N, 1) m; ``2 * (T - window - horizon_frames)`` samples per episode.
    """
    if window < 1 or horizon_frames < 1:
        raise ValueError(f"window ({window}) and horizon_frames ({horizon_frames}) must be >= 1")
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        n = ep.frames - window - horizon_frames  # samples per axis
        xs, ys = [], []
        for axis in range(2):
            pos = ep.companion_pos[:, axis]
            if n > 0:
                xs.append(increment_windows(pos, window)[:n])
                t = np.arange(window, window + n)
                ys.append((pos[t + horizon_frames] - pos[t])[:, None])
        X = np.concatenate(xs) if xs else np.zeros((0, window))
        Y = np.concatenate(ys) if ys else np.zeros((0, 1))
        samples.append((X, Y))
    return _assemble(
        Kind.PREDICTOR,
        "paths",
        PATH_LAYOUT,
        path_feature_names(window),
        (f"disp_{horizon_frames}",),
        loaded,
        samples,
        None,
        {"window": window, "horizon_frames": horizon_frames},
    )


# ----------------------------------------------------------------------------- collision


def build_collision_dataset(
    episodes: Iterable[EpisodeLike],
    label_frames: int = 30,
    params: FeatureParams = FeatureParams(),
) -> Dataset:
    """The collision detector's dataset (SPEC §7, thesis 5.2.1).

    Args:
        episodes: ``Collision`` episodes (objects or files), flown until the drone hits.
        label_frames: the last this many frames of a trajectory that ended in a collision
            (``Outcome.COLLISION``, the collision frame included) are labelled 1 (30 = 1 s).
        params: the force parameters of ``F_o``.

    Returns:
        X (N, 6) = ``[F_o(3), v_R(3)]`` for every frame, Y (N, 1) in {0, 1}.
    """
    loaded = _load(episodes)
    samples = []
    for ep, _, _ in loaded:
        fo = obstacle_force(episode_world(ep), params)
        X = np.concatenate([fo, np.asarray(ep.drone_vel, dtype=np.float64)], axis=1)
        Y = np.zeros((ep.frames, 1))
        if ep.outcome == Outcome.COLLISION:
            Y[max(ep.frames - label_frames, 0) :] = 1.0
        samples.append((X, Y))
    return _assemble(
        Kind.COLLISION,
        "collision",
        COLLISION_LAYOUT,
        COLLISION_FEATURES,
        ("collision",),
        loaded,
        samples,
        None,
        {"label_frames": label_frames, "features": params.model_dump()},
    )


#: The contacts the collision detector foresees: everything but a person.
OBSTACLE_CONTACT = Contact.OBSTACLE | Contact.FLOOR | Contact.BOUNDS
#: Of a visited episode's frames that touch nothing soon, every this-many-th is kept.
VISITED_EVERY = 3


def visited_collision_samples(
    ep: Episode,
    label_frames: int = 30,
    every: int = VISITED_EVERY,
    params: FeatureParams = FeatureParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """Collision samples of an episode a policy flew (it flies on after a contact).

    Frame ``t`` is labelled 1 when the drone touches an obstacle, the floor or the bounds in
    one of the frames ``t .. t + label_frames - 1`` (as the last ``label_frames`` frames of a
    ``Collision`` episode are). Every positive frame is kept, and every ``every``-th frame
    besides (neighbouring frames are nearly the same state).

    Returns:
        X (n, 6) = ``[F_o(3), v_R(3)]``, Y (n, 1) in {0, 1}.
    """
    fo = obstacle_force(episode_world(ep), params)
    X = np.concatenate([fo, np.asarray(ep.drone_vel, dtype=np.float64)], axis=1)
    hits = np.concatenate([[0], np.cumsum((np.asarray(ep.contact) & OBSTACLE_CONTACT) != 0)])
    t = np.arange(ep.frames)
    soon = hits[np.minimum(t + label_frames, ep.frames)] - hits[t] > 0
    keep = soon | (t % every == 0)
    return X[keep], soon[keep, None].astype(np.float64)


def with_visited_states(
    base: Dataset, episodes: Iterable[Episode], label_frames: int = 30, every: int = VISITED_EVERY
) -> Dataset:
    """The collision dataset ``base`` plus the states policies visited, as *train* samples
    (:func:`visited_collision_samples`; validation and test stay ``base``'s), standardisation
    refitted on train. The thesis's detector never saw the states a policy flies through beside
    a wall and stays clear: in them it foresaw collisions that did not come, and its override
    took over (a wrecked episode). Taught those states, it keeps quiet in them.
    """
    if base.kind != Kind.COLLISION:
        raise ValueError(f"{base.name}: a {base.kind} dataset, not the collision detector's")
    params = FeatureParams(**base.info.get("features", {}))
    xs, ys, sources = [base.X], [base.Y], list(base.sources)
    src = [base.source]
    for ep in episodes:  # one at a time: a generator of episodes holds none of them
        x, y = visited_collision_samples(ep, label_frames, every, params)
        meta = ep.env.meta
        src.append(np.full(len(x), len(sources), dtype=np.int32))
        sources.append(Source(f"visited-{meta.name}", episode_sha256(ep), meta.type,
                              int(meta.index), "train", ep.frames, len(x)))  # fmt: skip
        xs.append(x)
        ys.append(y)
    X, Y = np.concatenate(xs), np.concatenate(ys)
    split = np.concatenate([base.split, np.zeros(len(X) - len(base.X), dtype=np.int8)])
    train = split == 0
    added = Y[len(base.X) :]
    return dataclasses.replace(
        base, X=X, Y=Y, split=split, source=np.concatenate(src), sources=tuple(sources),
        standardisation=Standardisation.fit(X[train], Y[train], standardise_y=False),
        info={**base.info, "visited": {"episodes": len(xs) - 1, "samples": len(added),
                                       "positives": int(added.sum()), "every": every}},
    )  # fmt: skip


def build_dataset(
    stage: str,
    episodes: Iterable[EpisodeLike],
    predictor: PathPredictor | None = None,
) -> Dataset:
    """Any stage's dataset: a policy stage, ``"paths"`` or ``"collision"``."""
    kind = get_stage(stage).kind
    if kind is not Kind.POLICY and predictor is not None:
        raise ValueError(f"stage {stage!r} takes no path predictor")
    if kind is Kind.PREDICTOR:
        return build_path_dataset(episodes)
    if kind is Kind.COLLISION:
        return build_collision_dataset(episodes)
    return build_policy_dataset(stage, episodes, predictor)


# ----------------------------------------------------------------------------- other layouts


def with_layout(dataset: Dataset, layout: str) -> Dataset:
    """A policy dataset's samples in another feature layout whose columns it holds (e.g.
    :data:`~nasfm.perception.features.WITHOUT_VELOCITY`: the same states without ``v_R``).

    Raises:
        ValueError: not a policy dataset, or ``layout`` needs a column the dataset lacks.
    """
    if dataset.kind != Kind.POLICY:
        raise ValueError(f"{dataset.name}: a {dataset.kind} dataset has no policy layout")
    names = LAYOUTS[layout]
    missing = [n for n in names if n not in dataset.feature_names]
    if missing:
        raise ValueError(f"{dataset.name}: layout {layout!r} needs {', '.join(missing)}, which "
                         f"the {dataset.layout!r} dataset lacks")  # fmt: skip
    cols = [dataset.feature_names.index(n) for n in names]
    s = dataset.standardisation  # per-column statistics: the kept columns keep theirs
    return dataclasses.replace(
        dataset, layout=str(layout), feature_names=tuple(names), X=dataset.X[:, cols].copy(),
        standardisation=Standardisation(s.x_mean[cols], s.x_std[cols], s.y_mean, s.y_std),
        info={**dataset.info, "layout_of": str(dataset.layout)},
    )  # fmt: skip
