"""The report's glossary: the terms, columns and rows of its tables, with their units.

Where a definition names a setting that has a parameter model (sensing, the expert's cruise
height, the collision radius, the robustness study's waiting rule), it takes the number from
there.
"""

from __future__ import annotations

from ..config import FULL_RUN, QUICK_RUN, SimParams
from ..control.expert import ExpertParams
from ..evaluation.robustness import HOLD_SETTLE_S, HOLD_WAIT_S, HOLD_WALK_M, MIN_WAIT_S, SETTLE_S
from ..sim.sensing import SensingParams
from ..stages import VARIANTS

__all__ = ["GLOSSARY"]

_SENSE = SensingParams()

#: (term, definition), shown as the report's glossary.
GLOSSARY: tuple[tuple[str, str], ...] = (
    (
        "metric (proxemic score)",
        "per frame, the share of the drone's ball (radius d_R = "
        "0.35 m) inside zone B plus half the share inside zone A, in [0, 1]: 1 with the whole "
        "drone in B, 0.5 wholly in A, 0 far away or inside C (thesis eq. 5.9). Tables give its "
        "mean over the frames of an episode, then over episodes.",
    ),
    (
        "d_A, d_B, d_C; zones A, B, C",
        "radii of three balls around the companion's centre "
        "point (ground position, 1.2 m up): C = closer than d_C = 0.81 m, the personal space the "
        "drone must not enter; B = between d_C and d_B = 1.6 m, where it should be; A = between "
        "d_B and d_A = 3.1 m, allowed but worse (`nasfm.world.metric.MetricParams`), m.",
    ),
    (
        "time in C",
        "share (0–1) of an episode's frames with the drone inside d_C of the "
        "companion; not seconds.",
    ),
    (
        "behind / beside",
        "share (0–1) of the frames where the companion walks (> 0.3 m/s) with "
        "the drone's bearing from the companion, relative to the walking direction, beyond 135° "
        "(behind) or within 45°–135° (beside).",
    ),
    (
        "stage",
        "the set of environment types a policy is trained on and the types it is "
        "scored on: AB (trained on A, B; scored on A, B), D (D; D), KL (K, L; L, M, C), Lab "
        "(Lab; Lab).",
    ),
    (
        "contact",
        "a frame in which the drone's body (radius 0.25 m) touches a person "
        "(companion or bystander), an obstacle (wall, trunk, canopy), the floor or the bounds of "
        "the environment; *contacts* count onsets (a touch lasting several frames counts once); "
        "*episodes w/ contact* count episodes with at least one.",
    ),
    (
        "braked",
        "for a controller over the braking safety filter: the share of its frames in which "
        "the filter raised the policy's command (how often the learned part alone would not "
        "have been safe). The row `expert + safety filter` is the expert flown over the same "
        "filter: its share is how often the filter brakes the behaviour the policies imitate.",
    ),
    (
        "success",
        "the companion reached its last goal, the drone touched nothing in any frame, "
        "and it ended within the social zone (< 3.6 m) of the companion. `outcome`/*reached* in a "
        "figure title is the companion's, not a success.",
    ),
    (
        "zones",
        "drone–companion distance (to the centre point): intimate < 0.45 m, personal "
        "0.45–1.2 m, social 1.2–3.6 m; shares of frames, 0–1. *bystander* columns use the nearest "
        "bot.",
    ),
    (
        "min TTC",
        "minimum time to collision with any person, s: with both keeping their "
        "velocity, the time until their horizontal gap falls to the sum of the radii; capped at "
        "10 s (never on a collision course).",
    ),
    ("path length", "length of the drone's path, m."),
    ("jerk", "mean norm of the change of the commanded acceleration per second, m/s³."),
    (
        "95 % CI",
        "for a mean metric: Student t interval over the episodes, clipped to [0, 1] "
        "(– for a single episode); for a ratio: paired percentile bootstrap.",
    ),
    (
        "ratio to the expert",
        "the row's mean metric ÷ the expert's over the same episodes "
        "(ours), or the thesis's 3-layer ÷ its expert (thesis).",
    ),
    (
        "thesis's method",
        "learned policy + learned path predictor + collision override, no "
        "safety filter — how the thesis flew every learned policy.",
    ),
    (
        "ours alone, ours + safety filter",
        "the headline's two rows of ours: the learned row (any model and variant) with the "
        "best validation score among those without the braking safety filter — what the "
        "learned policy does by itself — and among those over it.",
    ),
    (
        "contact onset",
        "a frame where the drone touches something it did not touch the frame before; the "
        "contact analysis classes each as companion, bystander, obstacle, floor or bounds.",
    ),
    (
        "w/o predictor, w/o collision override, + safety filter",
        "variants of the stage's best "
        "policy: constant-velocity prediction instead of the learned predictor; no collision "
        "override; the braking safety filter of `nasfm.control.safety` under it (ours; it "
        "brakes ahead of the response time of the vehicle flown, and for a person only when "
        "the drone is on a collision course with them at the present relative velocity).",
    ),
    (
        "w/ visited-state detector",
        "the variant of the stage's best policy that flies with `mlp2-visited`: the thesis's "
        "collision detector trained also on the states the DAgger policies visit flying alone "
        "(a state is positive when the drone touches an obstacle, the floor or the bounds "
        "within the next second), so that it does not take over where a policy flies clear "
        "beside a wall.",
    ),
    (
        "mlp3-dagger",
        "the 3-layer policy trained again on the states it visits itself, labelled "
        "by the expert (DAgger, beyond the thesis: one round mixed with the expert, then the "
        f"policy flies alone on fresh train environments, {FULL_RUN.dagger} iterations, "
        f"{QUICK_RUN.dagger} in a quick run; in "
        "stage AB every second of them has the companion stand a while at its goals); "
        "`mlp3-dagger-dart`: the same with noise injected into the commands flown while "
        "labelling (`nasfm reproduce --dart SIGMA`); `mlp3-dagger-robust`: the same flown under "
        "realistic flight (quadrotor + mocap + gusts and AR.Drone + on-board odometry in turn, "
        "each batch on a randomised vehicle and command latency, labelled by the expert "
        "planning through the vehicle flown).",
    ),
    (
        "mlp3-wide, mlp3-wide-dagger",
        "beyond the thesis's sizes, as its name says: the 3-layer shape with 64 units per "
        "hidden layer and no dropout (5,251 parameters on the 13 vertical features, 5,379 on "
        "the 15 full ones, against the thesis's 761 / 797), trained like the 3-layer policy "
        f"(`mlp3-wide`) and then taught by DAgger like `mlp3-dagger`, for {FULL_RUN.dagger_wide} "
        f"iterations ({QUICK_RUN.dagger_wide} in a quick run): the thesis's size stops gaining "
        "from more rounds, this one does "
        "not.",
    ),
    (
        "mlp3-wide-dagger-canopies",
        "beyond the thesis's protocol, as its name says: stage KL's wide policy taught by "
        "DAgger like `mlp3-wide-dagger`, each fresh iteration flying also "
        f"{dict(VARIANTS['mlp3-wide-dagger-canopies'].among)['C']} fresh C environments "
        f"(trees and passers-by; {QUICK_RUN.among_cap} in a quick run; numbered past every "
        "thesis set, so none of "
        "them a validation or test one). The thesis keeps C unseen by the KL policies, so its rows "
        "(alone, w/o collision override, + safety filter) are shown beside ours, never chosen "
        "as ours; the headline gives its C row apart.",
    ),
    (
        "expert, asfm, follow",
        "our privileged planner (MPPI, sees the future of the simulation); "
        "the aerial social force model baseline; a plain follow-me controller.",
    ),
    (
        "MSE, skill",
        "mean squared error of a prediction (ours in m² or (m/s²)²; the thesis's "
        "units are not stated); skill = 1 − MSE ÷ MSE of the naive model, comparable across "
        "units.",
    ),
    (
        "worker seconds",
        "CPU seconds the recording workers spent, the first compile of the "
        "numba kernels in each worker included.",
    ),
    (
        "conditions (Table 8.5)",
        "what the drone flies under: `ideal` (the thesis's point mass, exact state), "
        "`quadrotor+mocap` (a rigid-body quadrotor behind a cascaded autopilot, 240 Hz "
        f"sub-steps; motion-capture position with {_SENSE.mocap_sigma * 1e3:g} mm noise, "
        f"{_SENSE.mocap_latency * 1e3:g} ms latency and dropouts), "
        "`quadrotor+mocap+gusts` (the same in Dryden turbulence), `ardrone+onboard` (the "
        f"AR.Drone 2.0's velocity interface; on-board odometry drifting {_SENSE.drift_h} "
        "m/√s); the realistic ones also deliver the command one control step late",
    ),
    (
        "ratio to ideal",
        "the row's mean metric over the same controller's mean metric under `ideal` in the "
        "same environments",
    ),
    (
        "height err. m",
        f"mean over frames of |drone height − {ExpertParams().cruise_height} m|, the expert's "
        "cruise height (the thesis's real drone flew at the wrong height)",
    ),
    (
        "wait drift m",
        f"while the companion stands still for at least {MIN_WAIT_S:g} s, after the first "
        f"{SETTLE_S:g} s: the largest horizontal distance of the drone from where it was then; "
        "the largest over the episodes (– where nobody waits)",
    ),
    (
        "hold (type)",
        "the hold test of Table 8.5: an open field, nobody else around; the companion walks "
        f"{HOLD_WALK_M:g} m, stands {HOLD_WAIT_S:g} s and walks on; its wait drift (after "
        f"{HOLD_SETTLE_S:g} s) is how far the drone wanders while its person stands",
    ),
    (
        "min clearance m",
        "the smallest distance from the drone's centre to a solid or a wall over the "
        "episodes (the floor and ceiling not counted); the collision radius is "
        f"{SimParams().collision_radius} m",
    ),
)
