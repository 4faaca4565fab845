"""The learning stages: which environments each learned module is trained and tested on.

One table for the whole package (SPEC §3, §9, §10; thesis 5.1, 5.2, 6.x, 8.1). A *stage* is a
dataset and the models trained on it: the four policy stages (AB, D, KL, Lab), the path
predictor's (``paths``) and the collision detector's (``collision``). Every module that needs a
stage's types, feature layout or test environments reads them here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "POLICY_STAGES",
    "PREFERRED",
    "STAGES",
    "VARIANTS",
    "ModelKind",
    "Stage",
    "Variant",
    "among_variants",
    "best_order",
    "find_model_file",
    "get_stage",
    "model_filename",
    "model_stem",
    "policy_models",
    "policy_stage",
    "rl_variants",
    "robust_variant",
    "sensed_variants",
    "stage_of_type",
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
        dagger_waits: types of which every second fresh DAgger environment has the companion
            stand a while at its goals (:func:`~nasfm.world.generate.with_waits`): in the open
            field's types it never stands, yet the hold test flies the stage's policies round a
            person who does (beyond the thesis; its demonstrations stay as they were).
    """

    name: str
    kind: ModelKind
    train_types: tuple[str, ...]
    eval_types: tuple[str, ...] = ()
    layout: str = ""
    obstacles: bool = False
    bench_type: str = ""
    dagger_waits: tuple[str, ...] = ()


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("AB", ModelKind.POLICY, ("A", "B"), ("A", "B"), "vertical", False, "A", ("A", "B")),
        Stage("D", ModelKind.POLICY, ("D",), ("D",), "vertical", False, "D"),
        Stage("KL", ModelKind.POLICY, ("K", "L"), ("L", "M", "C"), "full", True, "L"),
        Stage("Lab", ModelKind.POLICY, ("Lab",), ("Lab",), "full", True, "Lab"),
        Stage("paths", ModelKind.PREDICTOR, ("Paths",), layout="increments"),
        Stage("collision", ModelKind.COLLISION, ("Collision",), layout="collision"),
    )
}

#: The policy stages, in the order of the thesis's tables.
POLICY_STAGES: tuple[str, ...] = tuple(n for n, s in STAGES.items() if s.kind is ModelKind.POLICY)


@dataclass(frozen=True)
class Variant:
    """One policy variant: a row of the variant table :data:`VARIANTS`.

    Everything else is derived from the rows: the file name (:func:`model_stem`), the rows of
    the closed-loop tables, the DAgger runs of ``nasfm reproduce``, the candidates for "ours"
    and for the best policy (the one flown with the ablations), the report's names.

    Attributes:
        name: the model name of its files and rows (``policy-<stage>-<name>.npz``).
        network: the network (:data:`nasfm.learn.models.MODELS`); a DAgger variant starts from
            the stage's behaviour-cloned one.
        dagger: taught by DAgger (the pipeline's DAgger stage trains it); else trained by
            behaviour cloning with the stage's other models.
        dart: a DAgger variant trained only with command noise (``--dart`` > 0: True), only
            without it (False), or either way (None).
        robust: DAgger flown under realistic flight on randomised vehicles (trained where the
            run's ``robust`` setting is on).
        sensed: DAgger whose learner flies and sees the world sensed on board (``+seen``: its
            features from the range sensor's memory and the camera's tracks, at the drone's own
            estimate) while the privileged expert labels from the truth ("learning by
            cheating"); trained, like a robust one, where the run's ``robust`` setting is on;
            the robustness study flies it only where the world is sensed, and in the ideal
            simulator (its ratio's reference).
        among: (type, fresh environments per DAgger iteration) of test types it is also taught
            among — beyond the thesis's protocol, so never "ours" (the thesis keeps those
            types unseen); it flies beside ours on those types.
        stages: the policy stages that train it (empty: every one).
        best: its preference for the best policy, which flies the ablations (lower first;
            None: never the best).
        entry: its key in a stage's learning results (default: its name).
        rl_of: the variant it is the reinforcement-learning fine-tuning of (the pipeline's RL
            stage trains it from that variant's file, :mod:`nasfm.pipeline.rl`); empty: none.
    """

    name: str
    network: str
    dagger: bool = False
    dart: bool | None = None
    robust: bool = False
    sensed: bool = False
    among: tuple[tuple[str, int], ...] = ()
    stages: tuple[str, ...] = ()
    best: int | None = None
    entry: str = ""
    rl_of: str = ""

    def __post_init__(self) -> None:
        if not self.dagger and (self.robust or self.sensed or self.among
                                or self.dart is not None):  # fmt: skip
            raise ValueError(f"variant {self.name}: robust, sensed, among and dart are DAgger's")
        if self.sensed and self.robust:
            raise ValueError(f"variant {self.name}: flown sensed or robust, not both")
        if self.rl_of and self.dagger:
            raise ValueError(f"variant {self.name}: fine-tuned by RL or taught by DAgger, not both")
        if self.among and len(self.stages) != 1:
            raise ValueError(f"variant {self.name}: taught among a test type, of one stage")
        if self.among and self.best is not None:
            raise ValueError(f"variant {self.name}: taught among a test type, never the best")

    @property
    def ours(self) -> bool:
        """Whether it keeps the thesis's protocol (never taught among a test type)."""
        return not self.among

    @property
    def types(self) -> tuple[str, ...]:
        """The test types it is taught among."""
        return tuple(t for t, _ in self.among)

    @property
    def key(self) -> str:
        """Its key in a stage's learning results."""
        return self.entry or self.name

    @property
    def staged(self) -> bool:
        """Whether a stage after behaviour cloning trains it (DAgger or RL): its file is an
        entry of the stage's learning results."""
        return self.dagger or bool(self.rl_of)

    def of_stage(self, stage: str) -> bool:
        """Whether ``stage`` trains it."""
        return not self.stages or stage in self.stages

    def trained(self, stage: str, dart: bool, robust: bool) -> bool:
        """Whether the DAgger stage trains it for ``stage`` in a run with command noise
        (``dart``) and the robust and sensed variants (DAgger under realistic flight or
        on-board sensing) on or off (``robust``)."""
        return (self.dagger and self.of_stage(stage) and self.dart in (None, dart)
                and (robust or not (self.robust or self.sensed)))  # fmt: skip


#: The variant table: every policy variant, in the order of the thesis's tables (the thesis's
#: linear, 3- and 5-layer networks, then beyond it). Adding a variant is adding a row.
VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("linear", "linear"),
        Variant("mlp3", "mlp3"),
        Variant("mlp5", "mlp5", best=5),
        Variant("mlp3-dagger", "mlp3", dagger=True, dart=False, best=4, entry="dagger"),
        Variant("mlp3-dagger-dart", "mlp3", dagger=True, dart=True, best=3, entry="dagger"),
        Variant("mlp3-dagger-robust", "mlp3", dagger=True, robust=True, entry="dagger_robust"),
        Variant("mlp3-dagger-sensed", "mlp3", dagger=True, sensed=True),
        Variant("mlp3-wide", "mlp3-wide"),
        Variant(
            "mlp3-wide-dagger", "mlp3-wide", dagger=True, dart=False, best=2, entry="dagger_wide"
        ),  # fmt: skip
        Variant(
            "mlp3-wide-dagger-dart",
            "mlp3-wide",
            dagger=True,
            dart=True,
            best=1,
            entry="dagger_wide",
        ),  # fmt: skip
        Variant(
            "mlp3-wide-dagger-canopies",
            "mlp3-wide",
            dagger=True,
            among=(("C", 35),),
            stages=("KL",),
        ),  # fmt: skip
        Variant("mlp3-dagger-rl", "mlp3", entry="rl", rl_of="mlp3-dagger"),
    )
}


def rl_variants() -> dict[str, Variant]:
    """The variants fine-tuned by reinforcement learning (:attr:`Variant.rl_of`), by name."""
    return {n: v for n, v in VARIANTS.items() if v.rl_of}


def policy_models() -> tuple[str, ...]:
    """Every variant's name, in table order."""
    return tuple(VARIANTS)


def best_order() -> tuple[str, ...]:
    """The variants that may be the best policy, most preferred first."""
    ranked = [v for v in VARIANTS.values() if v.best is not None]
    return tuple(v.name for v in sorted(ranked, key=lambda v: v.best))


def among_variants() -> dict[str, Variant]:
    """The variants taught among a test type (beyond the thesis's protocol), by name."""
    return {n: v for n, v in VARIANTS.items() if v.among}


def robust_variant() -> str:
    """The name of the variant flown under realistic flight (the robustness study shows it)."""
    return next(n for n, v in VARIANTS.items() if v.robust)


def sensed_variants() -> tuple[str, ...]:
    """The variants taught on the world sensed on board (:attr:`Variant.sensed`)."""
    return tuple(n for n, v in VARIANTS.items() if v.sensed)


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


def stage_of_type(env_type: str) -> str | None:
    """The policy stage whose models fly environments of ``env_type``: the stage it is a test
    type of, else the stage it is a training type of; None for a type no policy stage has."""
    for field in ("eval_types", "train_types"):
        for name in POLICY_STAGES:
            if env_type in getattr(STAGES[name], field):
                return name
    return None


def model_stem(kind: str, stage: str, name: str) -> str:
    """``"<kind>-<stage>-<model>"``: how a model file is named (without its suffix)."""
    return f"{kind}-{stage}-{name}"


def model_filename(kind: str, stage: str, name: str) -> str:
    """``"<kind>-<stage>-<model>.npz"``."""
    return model_stem(kind, stage, name) + ".npz"


#: The model of each kind used when a folder holds several and none is named: the thesis's
#: choices (the 5-layer predictor had the lowest MSE, the 2-layer detector the best accuracy).
PREFERRED = {ModelKind.PREDICTOR: "mlp5", ModelKind.COLLISION: "mlp2", ModelKind.POLICY: "mlp5"}


def find_model_file(
    folder: Path, kind: str, suffix: str, name: str | None = None, stage: str | None = None
) -> Path | None:
    """The ``<kind>-<stage>-<model><suffix>`` file of ``folder`` to use.

    Args:
        folder: the model folder.
        kind: ``policy``, ``predictor`` or ``collision``.
        suffix: ``.npz`` or ``.onnx``.
        name: a file name, a stem (``policy-KL-mlp3-dagger``) or a model name (``mlp3``);
            None: the only model of the kind, else the preferred one.
        stage: where several files fit, the one of this stage is taken (a hint: a file named
            in full is used whatever its stage).

    Returns:
        The file, or None when ``name`` is None and the folder has no model of the kind.

    Raises:
        ValueError: the named model is missing, or the choice is ambiguous (one line, listing
            the folder's models of the kind).
    """
    kind = ModelKind(kind)
    found = sorted(folder.glob(f"{kind}-*{suffix}"))

    def stem(p: Path) -> str:
        return p.name.removesuffix(suffix)

    def narrow(paths: list[Path]) -> list[Path]:
        if len(paths) > 1 and stage is not None:
            fit = [p for p in paths if stem(p).split("-")[1:2] == [stage]]
            return fit or paths
        return paths

    have = ", ".join(stem(p) for p in found) or "none"
    if name is not None:
        # a file named in full is taken whatever its kind: loading it then says what it holds
        picked = [p for p in sorted(folder.glob(f"*{suffix}")) if name in (p.name, stem(p))]
        picked = picked or narrow([p for p in found if stem(p).endswith(f"-{name}")])
        if not picked:
            raise ValueError(f"{folder}: no model named {name!r} (its {kind} models: {have})")
    elif len(found) <= 1:
        return found[0] if found else None
    else:
        picked = narrow(found)
        if len(picked) > 1:
            picked = [p for p in picked if stem(p).endswith(f"-{PREFERRED[kind]}")] or picked
    if len(picked) > 1:
        raise ValueError(f"{folder}: several {kind} models fit ({have}): name one")
    return picked[0]
