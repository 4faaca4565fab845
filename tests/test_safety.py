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
