"""How many environments of each type the thesis used, and which are train, val and test.

Splits are by whole trajectory (environment index), never by frame (SPEC §3).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FRESH_START", "SPLITS", "Split", "fresh_indices", "split_indices"]


@dataclass(frozen=True)
class Split:
    """Index ranges ``[start, stop)`` of one environment type's train / val / test sets."""

    count: int
    train: tuple[int, int]
    val: tuple[int, int]
    test: tuple[int, int]

    def indices(self, part: str) -> range:
        lo, hi = getattr(self, part)
        return range(lo, hi)


def _seq(train: int, val: int, test: int) -> Split:
    return Split(
        train + val + test, (0, train), (train, train + val), (train + val, train + val + test)
    )


#: SPEC §3. M and C are test only (20 generated, the first 15 / 10 evaluated);
#: Lab: val = first 16, test = next 16, train = last 68.
SPLITS: dict[str, Split] = {
    "A": _seq(62, 8, 10),
    "B": _seq(62, 8, 10),
    "D": _seq(55, 10, 15),
    "K": _seq(70, 15, 15),
    "L": _seq(90, 20, 20),
    "M": Split(20, (0, 0), (15, 20), (0, 15)),
    "C": Split(20, (0, 0), (10, 20), (0, 10)),
    "Lab": Split(100, (32, 100), (0, 16), (16, 32)),
    "Paths": _seq(40, 10, 10),
    "Collision": _seq(400, 100, 100),
}


def split_indices(env_type: str, part: str, limit: int | None = None) -> list[int]:
    """Environment indices of ``part`` ("train", "val" or "test") of a type, the first ``limit``."""
    try:
        split = SPLITS[env_type]
    except KeyError:
        raise ValueError(
            f"unknown environment type {env_type!r}: one of {', '.join(SPLITS)}"
        ) from None
    if part not in ("train", "val", "test"):
        raise ValueError(f"unknown split {part!r}: one of train, val, test")
    idx = list(split.indices(part))
    return idx if limit is None else idx[:limit]


#: The first index of the *fresh* environments of a type: past every split and every
#: environment a learning stage generates (DAgger's fresh ones start past the split, its
#: taught-among ones at 1,000), so no stage trains, chooses or tests on them. The headline's
#: rows fly them to measure contact rates on many environments (``nasfm reproduce``).
FRESH_START = 1_000_000


def fresh_indices(count: int) -> list[int]:
    """The indices of ``count`` fresh environments of a type (:data:`FRESH_START` on)."""
    if count < 0:
        raise ValueError(f"fresh environments: {count} is not a count")
    return list(range(FRESH_START, FRESH_START + count))
