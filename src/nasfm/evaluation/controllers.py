"""Controllers by name: the baselines and the learned controllers of a model folder.

The command line names a controller as text (``expert``, ``asfm:PARAMS.yaml``, ``follow``,
``straight``, each optionally ``,safety=on`` over the braking safety filter;
``nasfm:MODEL_DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off][,safety=on]``);
:func:`parse_controller` turns it into a typed, picklable
:data:`ControllerSpec` once, at the edge, and everything after works with the object.
:func:`stage_controllers` lists the controllers compared on a stage's test environments.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..control import CONTROLLERS, make_controller
from ..control.safety import SafetyFilter, SafetyParams
from ..learn.learned import CONSTANT_VELOCITY, OFF, LearnedSpec, parse_learned
from ..learn.options import SAFETY_SUFFIX, VISITED_DETECTOR
from ..sim.rollout import Controller
from ..stages import (
    VARIANTS,
    ModelKind,
    among_variants,
    best_order,
    model_stem,
    policy_models,
    policy_stage,
)

__all__ = [
    "AMONG_VARIANTS",
    "RL_ROW",
    "BASELINES",
    "best_policy",
    "ROW_VARIANTS",
    "VISITED_SUFFIX",
    "BASELINE_SAFETY",
    "BaselineSpec",
    "FILTERED_EXPERT",
    "ControllerSpec",
    "cache_key",
    "controller_choices",
    "has_model",
    "SAFETY_SUFFIX",
    "is_filtered",
    "is_learned",
    "parse_controller",
    "taught_among",
    "stage_controllers",
]


@dataclass(frozen=True)
class BaselineSpec:
    """A controller that needs no trained model: ``NAME`` or ``NAME:ARGUMENT``, over the
    braking safety filter if ``safety``."""

    text: str
    safety: bool = False

    @property
    def key(self) -> str:
        return self.text + (BASELINE_SAFETY if self.safety else "")

    def build(self) -> Controller:
        inner = make_controller(self.text)
        return SafetyFilter(inner) if self.safety else inner


#: The option that puts a baseline over the braking safety filter (``expert,safety=on``).
BASELINE_SAFETY = ",safety=on"
#: The baseline row flown over the safety filter beside the learned ones: how often the filter
#: brakes the expert itself is the floor for how seldom it can brake a policy imitating it.
FILTERED_EXPERT = "expert" + SAFETY_SUFFIX


ControllerSpec = BaselineSpec | LearnedSpec


def cache_key(spec: ControllerSpec) -> str:
    """What a cached row of ``spec`` depends on: its :attr:`key`, and over the safety filter
    the filter's settings too (a changed filter flies its rows again)."""
    if not spec.safety:
        return spec.key
    return f"{spec.key}|{SafetyParams().model_dump_json()}"


def controller_choices() -> str:
    """The controllers the command line knows, for help texts and errors."""
    return ", ".join([*sorted(CONTROLLERS), "asfm:PARAMS.yaml", "nasfm:MODEL_DIR[,...]"])


def parse_controller(text: str) -> ControllerSpec:
    """A controller named on the command line.

    Raises:
        ValueError: an unknown name (listing the known ones) or bad ``nasfm:`` options.
    """
    name, _, arg = text.partition(":")
    if name == "nasfm":
        return parse_learned(arg)
    base, comma, option = text.rpartition(",")
    if not comma or not option.startswith("safety="):
        base, option = text, ""
    elif option not in ("safety=on", "safety=off"):
        raise ValueError(f"{text}: safety= takes on or off")
    name = base.partition(":")[0]
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}: choose one of {controller_choices()}")
    return BaselineSpec(base, safety=option == "safety=on")


def has_model(folder: Path, kind: str, stage: str, name: str) -> bool:
    """Whether ``folder`` holds the model ``<kind>-<stage>-<name>`` (any suffix)."""
    return any(folder.glob(model_stem(kind, stage, name) + ".*"))


def _present(folder: Path, stage: str) -> list[str]:
    """The policy models of ``stage`` in ``folder``, in table order."""
    return [m for m in policy_models() if has_model(folder, ModelKind.POLICY, stage, m)]


#: The row suffix of a learned policy flown with the collision detector taught the states the
#: DAgger policies visit (where the model folder has it).
VISITED_SUFFIX = " w/ visited-state detector"
#: Ablation rows of the stage's best policy, beyond the thesis's method: row suffix -> options.
ROW_VARIANTS: dict[str, dict[str, Any]] = {
    " w/o predictor": {"predictor": CONSTANT_VELOCITY},
    " w/o collision override": {"collision": OFF},
    SAFETY_SUFFIX: {"safety": True},
    " w/o collision override" + SAFETY_SUFFIX: {"collision": OFF, "safety": True},
    VISITED_SUFFIX: {"collision": VISITED_DETECTOR},
    VISITED_SUFFIX + SAFETY_SUFFIX: {"collision": VISITED_DETECTOR, "safety": True},
}
#: The variants of a policy taught among a test type (:func:`~nasfm.stages.among_variants`):
#: alone, as flown best by the wide DAgger policy, and over the filter.
AMONG_VARIANTS = (" w/o collision override", SAFETY_SUFFIX)
#: How a policy fine-tuned by reinforcement learning (:func:`~nasfm.stages.rl_variants`) flies
#: its row: as it was trained (:class:`~nasfm.learn.vector_env.BatchedCompanionEnv`), the
#: companion predicted at constant velocity, with no collision override (flown with the
#: thesis's detector it inherited that detector's failures on types B and D:
#: docs/history.md).
RL_ROW = {"predictor": CONSTANT_VELOCITY, "collision": OFF}
#: Baselines: never candidates for "our best learned variant".
BASELINES = ("expert", "asfm", "follow")


def best_policy(present: list[str]) -> str:
    """The policy that gets the variants: the first present of the variant table's order of
    preference (:func:`~nasfm.stages.best_order`: the wide DAgger one, the 3-layer DAgger one,
    each with noise injection before without, the 5-layer one), else the first present."""
    return next(m for m in (*best_order(), *present) if m in present)


def is_learned(row: str) -> bool:
    """Whether a row of :func:`stage_controllers` is a learned policy (any variant)."""
    return row.partition(" ")[0] in VARIANTS


def taught_among(row: str) -> tuple[str, ...]:
    """The test types a learned row's policy was taught among, beyond the thesis's protocol
    (:attr:`~nasfm.stages.Variant.among`; empty for every other row)."""
    variant = VARIANTS.get(row.partition(" ")[0])
    return () if variant is None else variant.types


def is_filtered(row: str) -> bool:
    """Whether a row flies over the braking safety filter."""
    return row.endswith(SAFETY_SUFFIX)


def stage_controllers(
    stage: str,
    models_dir: str | None,
    baselines: tuple[str, ...] = BASELINES,
    ablations: bool = True,
) -> dict[str, ControllerSpec]:
    """The controllers compared on a stage's environments: row name -> controller.

    The baselines; every trained policy of the stage (``policy-<stage>-<model>`` in
    ``models_dir``) flown as the thesis flew its policies — with the learned path predictor
    and the collision override, no safety filter — in a row named after the model (a policy
    fine-tuned by RL as it was trained: :data:`RL_ROW`); and for
    the best policy (the DAgger one, else the 5-layer one) the :data:`ROW_VARIANTS`: without the
    predictor, without the collision override, over the braking safety filter, both of the
    latter, and (where the folder has it) with the collision detector taught the states the
    DAgger policies visit, alone and over the filter; a policy taught among a test type
    (:func:`~nasfm.stages.among_variants`) flies the :data:`AMONG_VARIANTS` too, and is never
    the best one. With ``ablations`` the expert flies over
    the filter too (:data:`FILTERED_EXPERT`), the measure of how often the filter brakes the
    behaviour the policies imitate.
    """
    policy_stage(stage)  # an unknown stage is refused here
    out: dict[str, ControllerSpec] = {b: parse_controller(b) for b in baselines}
    if ablations and "expert" in baselines:
        out[FILTERED_EXPERT] = BaselineSpec("expert", safety=True)
    if models_dir is None:
        return out
    folder = Path(models_dir)
    present = _present(folder, stage)

    def learned(model: str, name: str, **options: Any) -> LearnedSpec:
        policy = model_stem(ModelKind.POLICY, stage, model)
        return LearnedSpec(str(folder), policy=policy, name=name, **options)

    among = among_variants()
    for m in present:
        out[m] = learned(m, m, **(RL_ROW if m in VARIANTS and VARIANTS[m].rl_of else {}))
        if ablations and m in among:
            for suffix in AMONG_VARIANTS:
                out[m + suffix] = learned(m, m + suffix, **ROW_VARIANTS[suffix])
    ours = [m for m in present if m not in among]
    if ablations and ours:
        best = best_policy(ours)
        for suffix, options in ROW_VARIANTS.items():
            detector = options.get("collision")
            if detector not in (None, OFF) and not has_model(
                folder, ModelKind.COLLISION, "collision", detector
            ):
                continue  # a variant detector the folder does not have
            out[best + suffix] = learned(best, best + suffix, **options)
    return out
