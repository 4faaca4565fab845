"""Generating environments by type, index and seed (the public API)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..spec import (
    EnvSpec,
    Meta,
)
from ..splits import split_indices
from .collision import gen_collision
from .layout import _MAX_ATTEMPTS, TYPE_CODES, Layout, _check_layout, _place, _random_frame, _Retry
from .pieces import _crossing_bots
from .types import gen_a, gen_b, gen_c, gen_d, gen_k, gen_l, gen_lab, gen_m, gen_paths

GENERATORS: dict[str, Callable[[np.random.Generator], Layout]] = {
    "A": gen_a,
    "B": gen_b,
    "D": gen_d,
    "K": gen_k,
    "L": gen_l,
    "M": gen_m,
    "C": gen_c,
    "Lab": gen_lab,
    "Paths": gen_paths,
    "Collision": gen_collision,
}

#: The generated types, in SPEC §3 order.
ENV_TYPE_NAMES: tuple[str, ...] = tuple(GENERATORS)


# ----------------------------------------------------------------------------- public API


def env_name(env_type: str, index: int) -> str:
    """The name of a generated environment, also its file stem: ``"K-0003"``."""
    return f"{env_type}-{index:04d}"


#: the seed-sequence tag of a type's set with passers-by (:func:`generate`)
_PASSERS_TAG = 0x70617373
#: the seed-sequence tag of the waits :func:`with_waits` draws
_WAITS_TAG = 0x77616974
#: s, the range a companion of :func:`with_waits` stands at each goal but its last
WAIT_RANGE = (3.0, 12.0)


def generate(env_type: str, index: int, seed: int, passers_by: bool = False) -> EnvSpec:
    """One environment of a type: a pure function of ``(env_type, index, seed, passers_by)``.

    Args:
        env_type: one of :data:`ENV_TYPE_NAMES`.
        index: ≥ 0, the environment's number within its set.
        seed: ≥ 0, the seed of the set.
        passers_by: a set of its own (drawn from another seed sequence, named
            ``K+passers-0003``) in which a layout without bots gets 4–6 passers-by
            crossing the companion's path as in D and C — training environments for the
            types whose thesis sets have no people but the companion (a layout with bots
            keeps its own).

    Raises:
        ValueError: an unknown type, or a negative index or seed.
    """
    try:
        gen = GENERATORS[env_type]
    except KeyError:
        known = ", ".join(ENV_TYPE_NAMES)
        raise ValueError(f"unknown environment type {env_type!r}: use one of {known}") from None
    if index < 0 or seed < 0:
        raise ValueError(f"index ({index}) and seed ({seed}) must be ≥ 0")
    tags = [seed, index, TYPE_CODES[env_type], *([_PASSERS_TAG] if passers_by else [])]
    rng = np.random.default_rng(np.random.SeedSequence(tags))
    name = env_name(f"{env_type}+passers" if passers_by else env_type, index)
    meta = Meta(type=env_type, seed=seed, index=index, name=name)
    for _ in range(_MAX_ATTEMPTS):
        try:
            lay = gen(rng)
            if passers_by and not lay.bots:
                lay.bots = _crossing_bots(rng, lay, int(rng.integers(4, 7)))
            _check_layout(lay)
        except _Retry:
            continue
        return _place(lay, _random_frame(rng, lay), meta)
    raise RuntimeError(f"{name}: no valid layout in {_MAX_ATTEMPTS} draws")


def generate_many(env_type: str, count: int, seed: int, start: int = 0) -> list[EnvSpec]:
    """Environments ``start … start + count − 1`` of a type's set (see :func:`generate`)."""
    return [generate(env_type, i, seed) for i in range(start, start + count)]


def split_specs(
    types: Sequence[str], part: str, seed: int, limit: int | None = None
) -> list[EnvSpec]:
    """The environments of ``part`` ("train", "val" or "test") of each type, the first ``limit``
    of each (all if None), in type order (:func:`~nasfm.world.splits.split_indices`)."""
    return [generate(t, i, seed) for t in types for i in split_indices(t, part, limit)]


def with_waits(spec: EnvSpec) -> EnvSpec:
    """The same environment with its companion standing a while at each goal but the last.

    The waits are drawn uniformly from :data:`WAIT_RANGE`, from a seed sequence of the
    environment's ``(seed, index, type)`` and a tag of their own, so they are a pure function
    of the environment; its name gets ``+waits`` (``A+waits-0071``) and its time limit the
    waits' sum. Training environments for the types whose companion never stands (A, B):
    the states round a standing person, which the hold test and the Lab's waits fly.

    Raises:
        ValueError: the companion already waits, or follows a recorded track.
    """
    c, meta = spec.companion, spec.meta
    if c.wait is not None or c.track is not None:
        raise ValueError(f"{meta.name}: the companion already waits or follows a track")
    tags = [meta.seed, meta.index, TYPE_CODES[meta.type], _WAITS_TAG]
    rng = np.random.default_rng(np.random.SeedSequence(tags))
    wait = [*rng.uniform(*WAIT_RANGE, size=len(c.goals) - 1).tolist(), 0.0]
    stem, _, index = meta.name.rpartition("-")
    return spec.model_copy(update={
        "companion": c.model_copy(update={"wait": wait}),
        "meta": meta.model_copy(update={"name": f"{stem}+waits-{index}"}),
        "time_limit": spec.time_limit + sum(wait),
    })  # fmt: skip
