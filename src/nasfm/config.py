"""Typed, frozen, validated settings.

One frozen pydantic model per concept; every number is a default a user can
override (``SimParams(a_max=2.0)``). Derived quantities are properties.
"""

from __future__ import annotations

import enum
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "A_MAX",
    "CONTROL_RATE",
    "V_MAX",
    "FeatureParams",
    "FlightName",
    "FULL_RUN",
    "Frozen",
    "QUICK_RUN",
    "RunSize",
    "PeopleParams",
    "SENSING_NAMES",
    "SensingMode",
    "SimParams",
    "WindMode",
]


#: The control rate, Hz: the simulator's step (``SimParams.dt = 1 / CONTROL_RATE``), the rate
#: recordings are resampled to, the deployed node's default. Its one home.
CONTROL_RATE = 30.0
#: The drone's acceleration limit per axis, m/s², and its speed limit, m/s: the defaults of
#: :class:`SimParams` and of every flight model's and the deployed core's limits. Their one home.
A_MAX = 3.0
V_MAX = 3.0


class Frozen(BaseModel):
    """The base of every settings model of the package: frozen, unknown fields rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class PeopleParams(Frozen):
    """Social force model of the companion and the bots (SPEC §4; Helbing & Molnár 1995)."""

    tau: float = Field(0.5, gt=0, description="relaxation time toward the desired velocity, s")
    radius: float = Field(0.3, gt=0, description="body radius, m")
    height: float = Field(1.8, gt=0, description="body height, m")
    a_person: float = Field(2.0, ge=0, description="person-person repulsion strength, m/s²")
    b_person: float = Field(0.3, gt=0, description="person-person repulsion range, m")
    a_obstacle: float = Field(5.0, ge=0, description="obstacle repulsion strength, m/s²")
    b_obstacle: float = Field(0.2, gt=0, description="obstacle repulsion range, m")
    anisotropy: float = Field(
        0.4,
        ge=0,
        le=1,
        description="lambda: weight of interactions behind a person (1 = isotropic)",
    )
    noise: float = Field(0.05, ge=0, description="std of the random acceleration, m/s²")
    max_speed_factor: float = Field(1.3, ge=1, description="speed cap as a multiple of desired")
    goal_radius: float = Field(0.5, gt=0, description="a goal is reached within this distance, m")
    force_tolerance: float = Field(
        1e-9,
        gt=0,
        description="m/s², a push on a person (by a person, a solid, a side of the bounds) is "
        "dropped where it is weaker than this: beyond person_cutoff, obstacle_cutoff",
    )
    neighbours: Literal["auto", "grid", "all_pairs"] = Field(
        "auto",
        description="how the pairs within person_cutoff are found: a cell grid, all pairs (the "
        "reference) or the cheaper of the two by head count; the same result bit for bit",
    )
    # What any person can do: a recorded walk beyond these is refused (nasfm.world.walks)
    run_speed: float = Field(
        12.5, gt=0, description="fastest a person moves (a sprinter's top speed, 12.4 m/s), m/s"
    )
    max_accel: float = Field(
        10.0, gt=0, description="largest acceleration of a person (a sprinter's start, ~1 g), m/s²"
    )
    accel_window: float = Field(
        0.5, gt=0, description="s, speed and acceleration are measured on mean velocities over this"
    )
    track_noise: float = Field(
        0.25, ge=0, description="m, how far a recorded position may stray from the true one"
    )

    @property
    def person_cutoff(self) -> float:
        """m: people whose centres are this far apart or farther push each other not at all.

        Where ``a_person exp((2 radius - d) / b_person)``, the largest push at distance ``d``,
        falls to ``force_tolerance`` (defaults: 7.03 m).
        """
        if self.a_person <= 0.0:
            return 0.0
        reach = 2.0 * self.radius + self.b_person * math.log(self.a_person / self.force_tolerance)
        return max(reach, 0.0)

    @property
    def obstacle_cutoff(self) -> float:
        """m: a footprint or a side of the bounds this far from a person or farther pushes it not
        at all: where ``a_obstacle exp((radius - d) / b_obstacle)`` falls to ``force_tolerance``
        (defaults: 4.77 m)."""
        if self.a_obstacle <= 0.0:
            return 0.0
        ratio = self.a_obstacle / self.force_tolerance
        return max(self.radius + self.b_obstacle * math.log(ratio), 0.0)


class SimParams(Frozen):
    """The simulator: time step, the drone's limits and contacts (SPEC §1, §2)."""

    dt: float = Field(1.0 / CONTROL_RATE, gt=0, description="time step, s")
    a_max: float = Field(A_MAX, gt=0, description="acceleration limit per axis, m/s²")
    v_max: float = Field(V_MAX, gt=0, description="speed limit, m/s")
    collision_radius: float = Field(0.25, gt=0, description="drone radius for contacts, m")
    people: PeopleParams = PeopleParams()

    @model_validator(mode="after")
    def _check(self) -> SimParams:
        if self.dt > 0.2:
            raise ValueError(f"dt = {self.dt} s is too coarse: use at most 0.2 s (default 1/30)")
        return self


class FeatureParams(Frozen):
    """The force features of SPEC §5 (thesis 4.2)."""

    a_obstacle: float = Field(1.0, description="object repulsion strength A_o")
    b_obstacle: float = Field(0.4, gt=0, description="object repulsion range B_o, m")
    d_obstacle: float = Field(0.35, description="object repulsion offset d_o, m")
    a_person: float = Field(2.0, description="pedestrian repulsion strength A_h")
    b_person: float = Field(0.6, gt=0, description="pedestrian repulsion range B_h, m")
    d_person: float = Field(0.81, description="pedestrian repulsion offset d_h, m")
    sensing_range: float = Field(
        5.0, gt=0, description="obstacles farther than this are ignored, m"
    )
    centre_height: float = Field(1.2, description="height of a person's centre point, m")
    horizon: float = Field(1.0, gt=0, description="path prediction horizon, s")


# The names of the realistic-flight choices (:mod:`nasfm.sim.conditions`), here so that an
# environment file (:mod:`nasfm.world.spec`) can name them as the command line does.


class FlightName(enum.StrEnum):
    """The flight models (:data:`nasfm.sim.flight.FLIGHT_MODELS`)."""

    IDEAL = "ideal"
    QUADROTOR = "quadrotor"
    ARDRONE = "ardrone"


class SensingMode(enum.StrEnum):
    """How the drone's own position and velocity are measured (:mod:`nasfm.sim.sensing`)."""

    EXACT = "exact"
    MOCAP = "mocap"
    ONBOARD = "onboard"


#: The sensing names, one table for the command line (``--sensing``) and an environment file's
#: ``flight.sensing``: name -> (how the drone's own state is measured, whether the people are
#: seen from the drone's own camera, so that its odometry error moves them too, whether the
#: drone senses the world on board: ``+seen``, the obstacles from its range sensor's local memory
#: and the people from its camera's detector and tracker, instead of the map and the truth).
SENSING_NAMES: dict[str, tuple[SensingMode, bool, bool]] = {
    **{m.value: (m, False, False) for m in SensingMode},
    "onboard+camera": (SensingMode.ONBOARD, True, False),
    **{f"{m.value}+seen": (m, True, True) for m in SensingMode},
}


class WindMode(enum.StrEnum):
    """Kinds of wind (:mod:`nasfm.sim.wind`)."""

    NONE = "none"
    STEADY = "steady"
    GUSTS = "gusts"


class RunSize(Frozen):
    """The counts ``nasfm reproduce`` is sized by: the full run's (the thesis's) and the quick
    run's. Their one home: the pipeline's settings, the command line's help and the report's
    glossary read them here."""

    per_split: tuple[int, int, int] | None = Field(
        description="environments per split (train, val, test) of each type; None: the thesis's"
    )
    epochs: int = Field(gt=0, description="training epochs of the first training")
    dagger: int = Field(ge=0, description="DAgger iterations of the 3-layer policy")
    dagger_wide: int = Field(ge=0, description="DAgger iterations of the wide policy")
    among_cap: int | None = Field(
        description="fresh environments per DAgger iteration of a type a variant is taught "
        "among, at most (None: the variant's own count)"
    )
    robust: bool = Field(
        description="train the robust and sensed variants (DAgger under realistic flight or "
        "on-board sensing)"
    )
    robust_count: int = Field(ge=0, description="test environments per type of the study")
    real_count: int | None = Field(description="Real environments flown (None: all)")
    real_epochs: int = Field(gt=0, description="training epochs of the real-people predictors")
    fresh: int = Field(
        ge=0,
        description="fresh environments per type the headline's rows also fly (contact "
        "rates on many episodes; never trained, chosen or tested on)",
    )
    rl_steps: int = Field(
        ge=0, description="env-steps of each stage's RL fine-tuning (0: no RL stage)"
    )
    rl_envs: int = Field(gt=0, description="environments in the RL fine-tuning's batch")


#: The full run: the thesis's counts.
FULL_RUN = RunSize(per_split=None, epochs=400, dagger=4, dagger_wide=8, among_cap=None,
                   robust=True, robust_count=8, real_count=None, real_epochs=30,
                   fresh=100, rl_steps=300_000, rl_envs=256)  # fmt: skip
#: ``--quick``: small counts and few epochs (minutes instead of the full run).
QUICK_RUN = RunSize(per_split=(8, 3, 3), epochs=30, dagger=2, dagger_wide=2, among_cap=2,
                    robust=False, robust_count=1, real_count=8, real_epochs=10,
                    fresh=3, rl_steps=1024, rl_envs=16)  # fmt: skip
