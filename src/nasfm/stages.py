"""The learning stages: which environments each learned module is trained and tested on.

One table for the whole package (SPEC §3, §9, §10; thesis 5.1, 5.2, 6.x, 8.1). A *stage* is a
dataset and the models trained on it: the four policy stages (AB, D, KL, Lab), the path
predictor's (``paths``) and the collision detector's (``collision``). Every module that needs a
stage's types, feature layout or test environments reads them here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = [
    "POLICY_STAGES",
    "STAGES",
    "ModelKind",
    "Stage",
    "get_stage",
    "policy_stage",
]


class ModelKind(enum.StrEnum):
    """Which learned module a dataset (and a model) is for."""

    POLICY = "policy"  # features -> acceleration (SPEC §9)
    PREDICTOR = "predictor"  # increments -> displacement 1 s ahead (SPEC §6)
    COLLISION = "collision"  # F_o, v_R -> collision within 1 s (SPEC §7)


@dataclass(frozen=True)
class Stage:
    """One learning stage.

    Attributes:
        name: ``"AB"``, ``"D"``, ``"KL"``, ``"Lab"``, ``"paths"`` or ``"collision"``.
        kind: the learned module its dataset trains.
        train_types: environment types whose demonstrations make the dataset.
        eval_types: environment types on which its models are flown in closed loop (policies).
        layout: the input layout of its models: a feature layout of
            :data:`nasfm.perception.features.LAYOUTS` (``"full"``: 15 values, ``"vertical"``: 13)
            for a policy, ``"increments"`` for the path predictor, ``"collision"`` for the
            collision detector.
        obstacles: its environments hold static obstacles, so the learned controller runs the
            collision override by default (in open space its false alarms near the floor only
            get in the way; SPEC §7).
        bench_type: the environment type the models benchmark flies a stage's policy in.
    """

    name: str
    kind: ModelKind
    train_types: tuple[str, ...]
    eval_types: tuple[str, ...] = ()
    layout: str = ""
    obstacles: bool = False
    bench_type: str = ""


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("AB", ModelKind.POLICY, ("A", "B"), ("A", "B"), "vertical", False, "A"),
        Stage("D", ModelKind.POLICY, ("D",), ("D",), "vertical", False, "D"),
        Stage("KL", ModelKind.POLICY, ("K", "L"), ("L", "M", "C"), "full", True, "L"),
        Stage("Lab", ModelKind.POLICY, ("Lab",), ("Lab",), "full", True, "Lab"),
        Stage("paths", ModelKind.PREDICTOR, ("Paths",), layout="increments"),
        Stage("collision", ModelKind.COLLISION, ("Collision",), layout="collision"),
    )
}

#: The policy stages, in the order of the thesis's tables.
POLICY_STAGES: tuple[str, ...] = tuple(n for n, s in STAGES.items() if s.kind is ModelKind.POLICY)


def get_stage(name: str) -> Stage:
    """The stage called ``name``.

    Raises:
        ValueError: unknown stage, listing the known ones.
    """
    try:
        return STAGES[name]
    except KeyError:
        raise ValueError(f"unknown stage {name!r}: one of {', '.join(STAGES)}") from None


def policy_stage(name: str) -> Stage:
    """The policy stage called ``name`` (AB, D, KL or Lab).

    Raises:
        ValueError: not a policy stage, listing them.
    """
    stage = STAGES.get(name)
    if stage is None or stage.kind is not ModelKind.POLICY:
        raise ValueError(f"unknown policy stage {name!r}: one of {', '.join(POLICY_STAGES)}")
    return stage
