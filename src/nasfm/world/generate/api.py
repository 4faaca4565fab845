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
