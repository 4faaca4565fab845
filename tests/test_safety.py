"""The braking safety filter: it stops a drone before any surface and leaves free flight alone."""

from __future__ import annotations

import numpy as np
import pytest

from nasfm.control.safety import SafetyFilter, SafetyParams, most_demanding_surface
from nasfm.control.simple import StraightController
from nasfm.sim.rollout import rollout
from nasfm.sim.state import from_specs
from nasfm.world.spec import parse_env


def spec(velocity, trunks=(), position=(0.0, 0.0, 1.5)):
    return parse_env(
        {
            "drone": {"position": list(position), "velocity": list(velocity)},
            "companion": {"position": [0.0, -8.0], "goals": [[60.0, -8.0]]},
            "trunks": list(trunks),
            "time_limit": 8.0,
        }
    )


COLUMN = {"center": [4.0, 0.0], "radius": 0.5, "height": 5.0}


def test_the_most_demanding_surface_is_the_one_approached():
    params = SafetyParams()
    # 1 m/s toward a column 1.0 m away (surface), 3 m above the floor
    world = from_specs([spec((1.0, 0.0, 0.0), [COLUMN], position=(2.5, 0.0, 3.0))])
    n, need, d = most_demanding_surface(world, params)
    np.testing.assert_allclose(n, [[-1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(d, [1.0])
    clear = 1.0 - 0.25 - params.margin
    np.testing.assert_allclose(need, [1.0 / (2.0 * (clear - 1.0 / 30.0))])
    # at rest, far from everything: nothing to brake for
    world = from_specs([spec((0.0, 0.0, 0.0), position=(0.0, 0.0, 2.0))])
    _, need, _ = most_demanding_surface(world, params)
    assert need[0] == 0.0
    # inside the margin of the floor: push up
    world = from_specs([spec((0.0, 0.0, -0.5), position=(0.0, 0.0, 0.3))])
    n, need, d = most_demanding_surface(world, params)
    np.testing.assert_allclose(n, [[0.0, 0.0, 1.0]])
    assert need[0] == pytest.approx(params.push + 0.5 * 30.0)


def test_a_lagging_vehicle_is_braked_for_earlier():
    """With a response time the filter counts the travel before its deceleration acts: the
    rollout tells it the flight model's (0 ideal, the AR.Drone's velocity loop, the
    quadrotor's rise time); ``lag`` set in the parameters wins."""
    from nasfm.sim.conditions import PRESETS
    from nasfm.sim.flight import ARDroneFlight, IdealFlight, QuadrotorFlight
    from nasfm.sim.flight.ardrone import RISE_TIME_ARDRONE
    from nasfm.sim.flight.quadrotor import RISE_TIME_CRAZYFLIE

    world = from_specs([spec((1.0, 0.0, 0.0), [COLUMN], position=(2.5, 0.0, 3.0))])
    clear = 1.0 - 0.25 - SafetyParams().margin
    _, need, _ = most_demanding_surface(world, SafetyParams(), lag=0.3)
    np.testing.assert_allclose(need, [1.0 / (2.0 * (clear - 1.0 * (1.0 / 30.0 + 0.3)))])
    _, fixed, _ = most_demanding_surface(world, SafetyParams(lag=0.1), lag=0.3)
    np.testing.assert_allclose(fixed, [1.0 / (2.0 * (clear - 1.0 * (1.0 / 30.0 + 0.1)))])
    told = {}
    for name in ("ideal", "quadrotor+mocap", "ardrone+onboard"):
        f = SafetyFilter(StraightController())
        rollout([spec((0.0, 0.0, 0.0))], f, max_steps=2, conditions=PRESETS[name])
        told[name] = f.lag
    assert told == {"ideal": 0.0, "quadrotor+mocap": RISE_TIME_CRAZYFLIE,
                    "ardrone+onboard": pytest.approx(RISE_TIME_ARDRONE)}  # fmt: skip
    assert IdealFlight().response_time == 0.0 < QuadrotorFlight().response_time
    assert ARDroneFlight().response_time == pytest.approx(RISE_TIME_ARDRONE)


@pytest.mark.parametrize("speed", [0.5, 1.5, 3.0])
def test_a_straight_flight_into_a_column_stops_before_it(speed):
    s = spec((speed, 0.0, 0.0), [COLUMN])
    (plain,) = rollout([s], StraightController())
    (safe,) = rollout([s], SafetyFilter(StraightController()))
    assert plain.contacts >= 1
    assert safe.contacts == 0
    gap = np.hypot(safe.drone_pos[:, 0] - 4.0, safe.drone_pos[:, 1]) - 0.5
    assert gap.min() >= 0.25  # never within the contact radius
    assert gap.min() < 1.0  # it did not stop absurdly early either


def test_free_flight_is_left_alone():
    s = spec((1.0, 0.0, 0.0), position=(0.0, 0.0, 2.0))
    (plain,) = rollout([s], StraightController())
    (safe,) = rollout([s], SafetyFilter(StraightController()))
    assert np.array_equal(plain.drone_pos, safe.drone_pos)


def _walker(pos, vel, drone=(0.0, 0.0, 1.5), drone_vel=(1.0, 0.0, 0.0)):
    """A world with the companion at ``pos`` walking at ``vel``, the drone flying at it."""
    world = from_specs([spec(drone_vel, position=drone)])
    return world.replace(people_pos=np.array([[pos]], dtype=np.float64),
                         people_vel=np.array([[vel]], dtype=np.float64))  # fmt: skip


def test_a_person_walking_past_is_not_braked_for():
    """Closing at 2.3 m/s along the nearest point's normal, but passing 1 m to the side: the
    normal alone asks for braking, the collision-course test sees their paths never meet."""
    world = _walker((2.0, 1.0), (-1.3, 0.0))
    _, old, _ = most_demanding_surface(world, SafetyParams(pass_by=False))
    u = np.array([2.0, 1.0]) / np.sqrt(5.0)  # drone -> person, horizontal
    v_n, clear = 2.3 * u[0], np.sqrt(5.0) - 0.3 - 0.25 - SafetyParams().margin
    np.testing.assert_allclose(old, [v_n**2 / (2.0 * (clear - v_n / 30.0))])
    assert old[0] > 0.5 * SafetyParams().decel  # the old test brakes
    _, need, _ = most_demanding_surface(world, SafetyParams())
    assert need[0] == 0.0  # the floor, 1.5 m below a level flight, asks nothing


def test_a_person_on_a_collision_course_is_braked_for_as_before():
    world = _walker((2.5, 0.0), (-1.3, 0.0))
    _, old, _ = most_demanding_surface(world, SafetyParams(pass_by=False))
    n, need, d = most_demanding_surface(world, SafetyParams())
    clear = 2.5 - 0.3 - 0.25 - SafetyParams().margin
    np.testing.assert_allclose(need, [2.3**2 / (2.0 * (clear - 2.3 / 30.0))])
    np.testing.assert_allclose(need, old)
    np.testing.assert_allclose(n, [[-1.0, 0.0, 0.0]], atol=1e-12)
    # over their head by less than the margin: inside, pushed up, course or not
    world = _walker((0.0, 0.0), (0.0, 0.0), drone=(0.0, 0.0, 2.2), drone_vel=(0.0, 0.0, 0.0))
    n, need, _ = most_demanding_surface(world, SafetyParams())
    np.testing.assert_allclose(n, [[0.0, 0.0, 1.0]])
    assert need[0] == pytest.approx(SafetyParams().push)


def test_the_collision_course_search_matches_dense_sampling():
    """The golden-section search for the least distance to a body over the horizon gives
    the verdict of 20,000 samples along the line, on 400 random encounters."""
    from nasfm.control.safety import _on_course
    from nasfm.world.shapes import trunk_nearest

    rng = np.random.default_rng(3)
    reach, checked = 0.45, 0
    for _ in range(400):
        x, y = rng.uniform(-4, 4, 2)
        z = rng.uniform(0.5, 3.0)
        v = rng.normal(0.0, 1.5, 3) * [1.0, 1.0, 0.3]
        horizon = rng.uniform(0.2, 3.0)
        t = np.linspace(0.0, horizon, 20001)
        dist = [trunk_nearest(x + v[0] * s, y + v[1] * s, z + v[2] * s, 0.0, 0.0, 0.3, 1.8)[3]
                for s in t]  # fmt: skip
        least = min(dist)
        if abs(least - reach) < 2e-3:
            continue  # on the boundary either verdict is right
        checked += 1
        assert _on_course(x, y, z, *v, 0.0, 0.0, 0.3, 1.8, reach, horizon) == (least <= reach)
    assert checked > 390


def test_over_the_filter_a_person_walking_into_the_drone_is_never_touched():
    """The people do not give way (SPEC §4): walking straight at the drone, the companion
    touches the plain one; over the filter the drone backs off. Walking past it 0.9 m to the
    side, the filter leaves the drone's flight exactly as it was."""

    def walk_at(lateral):
        return parse_env({
            "drone": {"position": [0.0, 0.0, 1.5], "velocity": [1.0, 0.0, 0.0]},
            "companion": {"position": [7.0, lateral], "goals": [[-30.0, lateral]]},
            "time_limit": 6.0,
        })  # fmt: skip

    (plain,) = rollout([walk_at(0.0)], StraightController())
    (safe,) = rollout([walk_at(0.0)], SafetyFilter(StraightController()))
    assert plain.contacts >= 1 and safe.contacts == 0
    (plain,) = rollout([walk_at(0.9)], StraightController())
    (safe,) = rollout([walk_at(0.9)], SafetyFilter(StraightController()))
    (old,) = rollout(
        [walk_at(0.9)], SafetyFilter(StraightController(), SafetyParams(pass_by=False))
    )
    assert plain.contacts == safe.contacts == 0
    assert np.array_equal(plain.drone_pos, safe.drone_pos)
    assert not np.array_equal(plain.drone_pos, old.drone_pos)  # the normal alone braked
