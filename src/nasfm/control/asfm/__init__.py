"""The Aerial Social Force Model (ASFM), the hand-designed baseline controller (SPEC §11, 3.4).

The drone is driven by the sum of social forces (thesis eq. 3.20-3.21, 3.30), read as an
acceleration (m/s²)::

    F_R = f_goal(T_c) + f_goal(T_p) + sum_j f_Rj + sum_o f_Ro

**Goal attraction** (eq. 3.22): ``f_goal = k (v0 e - v_R)`` toward a target point, ``e`` the unit
vector from the drone to the target. Two targets (thesis 3.4.3): ``T_c`` beside the companion's
present position and ``T_p`` beside the position the online predictor forecasts ``horizon`` (1 s)
ahead. The desired speed falls to zero at the target, ``v0 = min(v_zone, v_gain * distance)``, so
the drone settles instead of oscillating. Near the target the two forces add up to
``2 k v_gain (mean(T_c, T_p) - P_R) - 2 k v_R``; for a companion walking at constant velocity
``u`` the drone then rests at ``T_c + u (horizon / 2 - 1 / v_gain)``, i.e. exactly beside the
companion for the default ``v_gain = 2 / horizon``: the forecast cancels the lag of a pure pursuit.

**Target point (ours).** Beside the companion at ``target_distance`` (1.2 m) from its centre point
(ground position + ``centre_height`` = 1.2 m, the point of the metric, SPEC §5/§8), at
``cruise_height`` (2.2 m, above heads): the horizontal offset is
``sqrt(target_distance² - (height - centre_height)² - target_ahead²)`` (0.66 m at 2.2 m), at
least ``min_lateral`` (never straight over the head), to the left or right of the companion's
walking direction. 1.2 m keeps the drone's whole ball (radius
0.35 m) inside the best zone B of the metric (0.81-1.6 m). The walking direction is that of the
companion's velocity, held while it walks slower than ``heading_min_speed``; at the start the
drone's own bearing counts as "beside", so it starts on the side where it is, and it changes
side when it finds itself ``side_hysteresis`` over on the other side. In bounded rooms (Lab) the
target heights stay ``bounds_margin`` below the top.

**Target choice among obstacles (ours).** A target next to a column, under a beam or in a canopy
would pull the drone into it. So each frame the candidates (present side, other side) x
(``cruise_height``, ``alt_heights``) are judged by the clearance of both of their points (the
present one and the predicted one, so an obstacle is seen 1 s ahead) and of the straight way to
them, and the first with ``clearance`` is taken (:func:`choose_targets`): the drone drops under
a bridge's beam, or keeps the side away from a column or a wall.

**Detour (ours).** When the straight way to the target runs through the companion below head
height (changing sides), the target is replaced by a waypoint round the companion
(:func:`detour`).

**Object repulsion** (eq. 3.23-3.24): ``f_Ro = -grad U``, ``U = U0 exp(-|r_Ro| / c)``, i.e.
``(U0 / c) exp(-d_o / c) n_o`` with ``d_o`` the signed distance from the drone to the nearest
point of obstacle ``o`` and ``n_o`` the outward unit normal there, summed over the walls, trunks,
canopies, the floor and the faces of the bounds within ``sensing_range``. The nearest-point
machinery is :func:`nasfm.features.obstacle_force` (same exponential family with ``A = U0 / c``,
``B = c``, ``d = 0``).

**Person repulsion** (eq. 3.25-3.28), over the companion and the bots::

    f_Rj = A exp((d_R - d_Rj) / B) r_Rj / d_Rj * psi(phi, theta)
    psi = omega(phi) cos(theta) (h + xi omega(phi)),   omega = lam + (1 - lam)(1 + cos phi) / 2

``r_Rj`` runs from person j's centre point to the drone (3-D, length ``d_Rj``). ``phi`` is
measured in the ground plane: ``cos phi = -n_Rj . e_pj`` with ``n_Rj`` the horizontal unit vector
from the drone to the person and ``e_pj`` the person's walking direction (its velocity; a person
standing still counts as facing the drone, ``omega = 1``), so ``phi = 0`` in front of the person
and ``pi`` behind. ``theta`` is the elevation of ``r_Rj`` above the ground plane, so the force
fades over the person's head. ``h`` is the person's height (1.8 m, SPEC §2).

**Bodies (ours).** The social force fades above and behind a person, where the drone may still
touch the body. People's bodies (cylinders, ``body_radius`` x ``h``) therefore also repel like
objects, with a short range: ``(u0_body / c_body) exp(-d / c_body)`` (:func:`body_repulsion`).

**Speed zones** (eq. 3.31): with ``mu = min_j d_Rj / omega(phi_Rj)`` the drone's speed is capped
at ``v_safety`` when ``mu <= mu_safety``, ``v_cruise`` when ``mu <= mu_social`` and ``v_free``
otherwise. The cap limits the desired speed ``v0`` and the velocity the command leads to in one
step (``v_R + F_R dt``), braking if the drone is faster.

**Braking (ours).** The velocity component toward the nearest obstacle (floor and bounds
included) is then limited to ``brake_gain (d - brake_distance)``, so the goal forces cannot
push the drone through the exponential wall of a thin pole; likewise the approach speed to the
people's bodies, relative to each person's velocity (a bot walking into the drone makes it give
way). The command is finally scaled (direction kept) so that no axis exceeds ``a_max``, the
simulator's limit.

**Online path predictor** (thesis 3.4.1): :class:`~nasfm.perception.online.OnlinePathPredictor`.

Frames: world frame, z up (SPEC §1). The thesis is y-up; its "height" is our z.
"""

from ...perception.online import OnlinePathPredictor, PredictorParams
from .controller import ASFMController
from .forces import (
    anisotropic_factor,
    body_repulsion,
    brake_bodies,
    goal_attraction,
    object_repulsion,
    omega,
    person_repulsion,
    speed_limit,
    zone_ratio,
)
from .params import ASFMParams, ASFMParamsError, dump_params, load_params, parse_params, save_params
from .targets import (
    asfm_force,
    candidate_heights,
    candidate_targets,
    choose_targets,
    clearance,
    detour,
    nearest_obstacle,
)

__all__ = [
    "ASFMController",
    "ASFMParams",
    "ASFMParamsError",
    "OnlinePathPredictor",
    "PredictorParams",
    "anisotropic_factor",
    "asfm_force",
    "body_repulsion",
    "candidate_heights",
    "candidate_targets",
    "choose_targets",
    "clearance",
    "detour",
    "goal_attraction",
    "load_params",
    "brake_bodies",
    "nearest_obstacle",
    "object_repulsion",
    "parse_params",
    "dump_params",
    "omega",
    "person_repulsion",
    "save_params",
    "speed_limit",
    "zone_ratio",
]
