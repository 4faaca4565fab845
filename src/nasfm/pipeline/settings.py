"""What ``nasfm reproduce`` runs: its settings, with the defaults of the quick and full runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import FULL_RUN, QUICK_RUN, RunSize
from ..sim.conditions import IDEAL, Conditions
from ..stages import POLICY_STAGES, STAGES, VARIANTS, Variant

__all__ = [
    "PARTS",
    "STAGE_TYPES",
    "WIDE_ITERATIONS",
    "ReproduceSettings",
    "same_steps",
]

#: Policy stages and the environment types their demonstrations come from.
STAGE_TYPES: dict[str, tuple[str, ...]] = {n: STAGES[n].train_types for n in POLICY_STAGES}
PARTS = ("train", "val", "test")
#: DAgger iterations of the wide policy in the full run.
WIDE_ITERATIONS = FULL_RUN.dagger_wide


def same_steps(epochs: int, base: int, train: int) -> int:
    """Epochs on ``train`` samples that take as many gradient steps as ``epochs`` epochs on
    ``base`` samples (at least one): a model trained again on a grown dataset costs the same."""
    return max(1, round(epochs * base / train))


@dataclass(frozen=True)
class ReproduceSettings:
    """What ``nasfm reproduce`` runs.

    Attributes:
        out: the report folder (also holds the cache, the demonstrations and the models).
        quick: small counts and few epochs (minutes instead of the full run): the counts of
            :data:`~nasfm.config.QUICK_RUN`, else of :data:`~nasfm.config.FULL_RUN`.
        seed: seed of the environment generators and the training.
        per_split: with ``quick``, environments per split (train, val, test) of each type.
        epochs: training epochs (default 400, or 30 with ``quick``).
        eval_count: test environments per type in the evaluation (default: the thesis's).
        workers: parallel workers for recording and for the pieces not yet cached of the
            policies, DAgger, the closed loop and the robustness study (default: every core).
        executor: where the parallel pieces run (the demonstrations, and every piece of the
            stage runner): ``local`` processes or ``ray`` tasks.
        replays: replay pages written per stage.
        dagger: DAgger iterations of each stage's 3-layer and wide policies (0: none;
            default 2 with ``quick``, else 4 for the 3-layer policy and
            :data:`WIDE_ITERATIONS` for the wide one, which keeps gaining where the 3-layer
            one has stopped: :meth:`dagger_iterations_of`). The first mixes the expert in
            (beta 0.5), the later ones let
            the policy fly alone, each on fresh train environments (indices beyond the
            thesis's sets, so never a validation or test one), and fine-tune the last policy
            on everything labelled so far for as many gradient steps as ``epochs // 4``
            epochs of the demonstrations alone (so each fine-tuning costs the same, however
            large the aggregate has grown).
        dart: standard deviation of the noise injected into the commands DAgger flies, m/s²
            per axis (0: none); with noise the policy is the variant ``mlp3-dagger-dart``.
        robust: also train ``mlp3-dagger-robust`` per stage: the same DAgger, its iterations
            flown under realistic flight (quadrotor + mocap + gusts and AR.Drone + on-board
            odometry in turn), each batch of environments on its own randomised vehicle and
            command latency (domain randomisation), labelled by the expert planning through
            the vehicle flown; and ``mlp3-dagger-sensed``, DAgger on the world sensed on board
            (default: both on in the full run, off with ``quick``).
        robust_count: test environments per type of the robustness study (Table 8.5;
            default 1 with ``quick``, else 8; 0: no study).
        people: a Stanford Drone Dataset folder for the real-people stages (Table 8.6 and
            the predictor on real walkers); None skips them.
        fresh: fresh environments per type the headline's rows also fly (default 3 with
            ``quick``, else 100; 0: none; :mod:`nasfm.pipeline.fresh`).
        real_count: Real environments flown (default 8 with ``quick``, else all).
        rl_steps: env-steps of each stage's RL fine-tuning of its ``mlp3-dagger`` policy (the
            variant ``mlp3-dagger-rl``; :mod:`nasfm.pipeline.rl`; default: the run size's;
            0: no RL stage).
        rl_envs: environments in the RL fine-tuning's batch (default: the run size's).
        conditions: the flight model, sensing and wind of the whole run — the
            demonstrations, DAgger and the closed-loop tables (``--flight``; default: the
            thesis's ideal simulator). The robustness study flies its own four.
    """

    out: Path = Path("report")
    quick: bool = False
    seed: int = 0
    per_split: tuple[int, int, int] = QUICK_RUN.per_split  # type: ignore[assignment]
    epochs: int | None = None
    eval_count: int | None = None
    workers: int | None = None
    executor: str = "local"
    replays: int = 2
    dagger: int | None = None
    dart: float = 0.0
    robust: bool | None = None
    robust_count: int | None = None
    people: Path | None = None
    real_count: int | None = None
    fresh: int | None = None
    rl_steps: int | None = None
    rl_envs: int | None = None
    conditions: Conditions = IDEAL
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> RunSize:
        """The counts this run is sized by where no option sets them."""
        return QUICK_RUN if self.quick else FULL_RUN

    @property
    def train_epochs(self) -> int:
        return self.epochs if self.epochs is not None else self.size.epochs

    @property
    def dagger_iterations(self) -> int:
        """The 3-layer policy's DAgger iterations (0: no DAgger at all)."""
        return self.dagger if self.dagger is not None else self.size.dagger

    def dagger_iterations_of(self, model: str) -> int:
        """DAgger iterations of the policy ``model`` (``mlp3`` or ``mlp3-wide``; ``--dagger``
        sets both)."""
        if self.dagger is not None or model == "mlp3":
            return self.dagger_iterations
        return self.size.dagger_wide

    @property
    def dagger_epochs(self) -> int:
        """Each DAgger fine-tuning's length, in epochs of the demonstrations (the first
        training runs ``train_epochs``)."""
        return max(1, self.train_epochs // 4)

    def finetune_epochs(self, demonstrations: int, train: int) -> int:
        """Epochs of a DAgger fine-tuning on ``train`` samples: as many gradient steps as
        :attr:`dagger_epochs` epochs of the ``demonstrations`` alone (at least one epoch)."""
        return same_steps(self.dagger_epochs, demonstrations, train)

    def among_count(self, count: int) -> int:
        """Fresh environments per DAgger iteration of a type a variant is taught among
        (:attr:`~nasfm.stages.Variant.among`): its ``count``, at most the run size's cap."""
        cap = self.size.among_cap
        return count if cap is None else min(count, cap)

    def among_counts(self, among: Variant) -> dict[str, int]:
        """Type -> fresh environments per DAgger iteration of the variant ``among`` flies
        beside its stage's own (:meth:`among_count` of each)."""
        return {t: self.among_count(n) for t, n in among.among}

    def dagger_variants(self, stage: str) -> list[Variant]:
        """The variants the DAgger stage trains for ``stage`` in this run, in table order
        (:meth:`~nasfm.stages.Variant.trained`; none without DAgger iterations)."""
        if self.dagger_iterations == 0:
            return []
        dart, robust = self.dart > 0, self.robust_variant
        return [v for v in VARIANTS.values() if v.trained(stage, dart, robust)]

    def dagger_variant(self, model: str = "mlp3") -> str:
        """The name of the plain DAgger policy of the network ``model`` in this run
        (``<model>-dagger``, or with command noise ``<model>-dagger-dart``)."""
        dart = self.dart > 0
        return next(v.name for v in VARIANTS.values() if v.dagger and v.network == model
                    and v.ours and not v.robust and v.dart is dart)  # fmt: skip

    @property
    def robust_variant(self) -> bool:
        return self.robust if self.robust is not None else self.size.robust

    @property
    def robustness_count(self) -> int:
        return self.robust_count if self.robust_count is not None else self.size.robust_count

    @property
    def real_environments(self) -> int | None:
        """Real environments flown (None: all)."""
        return self.real_count if self.real_count is not None else self.size.real_count

    @property
    def fresh_count(self) -> int:
        """Fresh environments per type the headline's rows also fly (0: none)."""
        return self.fresh if self.fresh is not None else self.size.fresh

    @property
    def rl_steps_count(self) -> int:
        """Env-steps of each stage's RL fine-tuning (0: no RL stage)."""
        return self.rl_steps if self.rl_steps is not None else self.size.rl_steps

    @property
    def rl_envs_count(self) -> int:
        """Environments in the RL fine-tuning's batch."""
        return self.rl_envs if self.rl_envs is not None else self.size.rl_envs

    def test_count(self) -> int | None:
        if self.eval_count is not None:
            return self.eval_count
        return self.per_split[2] if self.quick else None

    def val_count(self) -> int | None:
        """Validation environments per type for the choice of our variant (None: all)."""
        return self.per_split[1] if self.quick else None
