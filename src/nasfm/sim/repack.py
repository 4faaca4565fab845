"""Replace some environments of a batch by others, in one call (a vector environment's reset).

:func:`put` splices the environments of a freshly packed batch (``from_specs`` of the new
environments) into an existing batch at given rows. The two batches may be padded to
different widths (people ``P``, goals ``G``, solids ``N``, track frames ``T``): both are first
widened to the larger of each, with the padding :func:`~nasfm.sim.state.from_specs` uses
(zeros and masked; a track's padded frames repeat its last one), so padding never changes a
result and the other rows step on exactly as before. Arrays are copied whole per field: no
loop over environments.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .state import WorldBatch

__all__ = ["put", "widen", "widths"]

#: Padded axes of the batch's fields: field name -> ((axis, width name), ...).
_P, _G, _N, _T = "P", "G", "N", "T"
PADDED: dict[str, tuple[tuple[int, str], ...]] = {
    **{n: ((1, _P),) for n in ("people_mask", "people_speed", "bot_home", "bot_away", "tracked",
                                "people_pos", "people_vel", "people_target")},
    **{n: ((1, _G),) for n in ("goals", "goals_mask", "goals_wait")},
    **{n: ((1, _N),) for n in ("kind", "param")},
    "track": ((1, _P), (2, _T)),
}  # fmt: skip


def widths(world: WorldBatch) -> dict[str, int]:
    """The padded widths of a batch: ``P`` people, ``G`` goals, ``N`` solids, ``T`` frames."""
    x = world.statics
    return {_P: x.people_mask.shape[1], _G: x.goals.shape[1], _N: x.solids.kind.shape[1],
            _T: x.track.shape[2]}  # fmt: skip


def _widen_array(name: str, a: np.ndarray, w: dict[str, int]) -> np.ndarray:
    axes = PADDED.get(name, ())
    for axis, dim in axes:
        extra = w[dim] - a.shape[axis]
        if extra < 0:
            raise ValueError(f"widen: {name} is {a.shape[axis]} wide on axis {axis}, > {w[dim]}")
        if extra:
            pad = [(0, 0)] * a.ndim
            pad[axis] = (0, extra)
            a = np.pad(a, pad, mode="edge" if dim == _T else "constant")
    return a


def _map(obj, fn):
    """``obj`` (a dataclass of batched fields, nested) with ``fn(name, array)`` applied."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = _map(v, fn)
        elif isinstance(v, np.ndarray):
            out[f.name] = fn(f.name, v)
        else:
            out[f.name] = v  # dt
    return type(obj)(**out)


def widen(world: WorldBatch, w: dict[str, int]) -> WorldBatch:
    """The same batch padded to the widths ``w`` (each at least the batch's own)."""
    return WorldBatch(
        _map(world.statics, lambda n, a: _widen_array(n, a, w)),
        _map(world.state, lambda n, a: _widen_array(n, a, w)),
    )


def _splice(base, fresh, index: np.ndarray):
    out = {}
    for f in dataclasses.fields(base):
        a, b = getattr(base, f.name), getattr(fresh, f.name)
        if dataclasses.is_dataclass(a):
            out[f.name] = _splice(a, b, index)
        elif isinstance(a, np.ndarray):
            if a.shape[1:] != b.shape[1:] or a.dtype != b.dtype:
                raise ValueError(f"put: {f.name} is {a.dtype}{a.shape[1:]} in the batch and "
                                 f"{b.dtype}{b.shape[1:]} in the new environments")  # fmt: skip
            a = a.copy()
            a[index] = b
            out[f.name] = a
        else:
            if a != b:
                raise ValueError(f"put: {f.name} is {a} in the batch and {b} in the new ones")
            out[f.name] = a
    return type(base)(**out)


def put(world: WorldBatch, index: np.ndarray, fresh: WorldBatch) -> WorldBatch:
    """``world`` with its rows ``index`` replaced by the environments of ``fresh``.

    Args:
        world: the batch (B environments).
        index: (k,) distinct rows of ``world``.
        fresh: k environments (``from_specs`` with the same params and flight model), row j
            going to row ``index[j]``.

    Returns:
        A new batch of B environments, padded to the larger widths of the two.

    Raises:
        ValueError: ``index`` and ``fresh`` differ in length, or the batches differ in a field
            that padding does not explain (another flight model, another ``dt``).
    """
    index = np.asarray(index, dtype=np.int64)
    if index.shape != (fresh.batch_size,):
        raise ValueError(f"put: {index.size} rows for {fresh.batch_size} new environments")
    a, b = widths(world), widths(fresh)
    w = {k: max(a[k], b[k]) for k in a}
    base = world if w == a else widen(world, w)
    new = fresh if w == b else widen(fresh, w)
    return WorldBatch(
        _splice(base.statics, new.statics, index), _splice(base.state, new.state, index)
    )
