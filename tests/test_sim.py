"""The batched simulator: invariants, limits, termination and batch equivalence."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nasfm.config import SimParams
from nasfm.control.simple import FollowController, StraightController
from nasfm.sim.engine import step
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Contact, Outcome, from_specs
from nasfm.world.geometry import nearest_box, nearest_sphere, nearest_trunk
from nasfm.world.spec import parse_env

DT = SimParams().dt  # s, the default time step

RC = SimParams().collision_radius
PR = SimParams().people.radius


def env(**kw):
    base = {
        "drone": {"position": [0.0, -1.5, 2.2]},
        "companion": {"position": [0.0, 0.0], "goals": [[12.0, 0.3]]},
    }
    base.update(kw)
    return parse_env(base)


K_ENV = env(
    trunks=[{"center": [6.0, 0.4], "radius": 0.5, "height": 6.0}],
    bots=[{"start": [6.0, -5.0], "goal": [6.0, 5.0], "speed": 1.0}],
)
WALL_ENV = env(
    walls=[{"center": [5.0, 0.0, 1.0], "size": [0.4, 6.0, 2.0], "yaw": 0.3}],
    companion={"position": [0.0, 0.0], "goals": [[4.0, 5.0], [10.0, 4.0]]},
)
CROWD_ENV = env(
    bots=[
        {"start": [3.0 + i, -4.0], "goal": [3.0 + i, 4.0], "speed": 0.6 + 0.1 * i} for i in range(5)
    ],
    canopies=[{"center": [8.0, -2.0, 1.5], "radius": 1.0}],
)


class Constant:
    """Fly a constant acceleration (to drive the drone into things)."""

    name = "constant"

    def __init__(self, accel):
        self.accel = np.asarray(accel, dtype=np.float64)

    def reset(self, world):
        pass

    def act(self, world):
        return np.broadcast_to(self.accel, (world.batch_size, 3)).copy()


class Toward:
    """PD toward a fixed point: pushes the drone against what stands in the way."""

    name = "toward"

    def __init__(self, target):
        self.target = np.asarray(target, dtype=np.float64)

    def reset(self, world):
        pass

    def act(self, world):
        return 3.0 * (self.target - world.drone_pos) - 1.0 * world.drone_vel


def footprint_clearance(ep):
    """(T, P) signed distance of every person's centre to the nearest obstacle footprint."""
    e = ep.env
    xy = ep.people_pos
    T, P = xy.shape[:2]
    pts = np.concatenate([xy, np.full((T, P, 1), 0.9)], axis=2)
    best = np.full((T, P), np.inf)
    for w in e.walls:
        if w.center[2] - w.size[2] / 2 < 1.8:
            _, d = nearest_box(pts, w.center, np.array(w.size) / 2, w.yaw)
            best = np.minimum(best, d)
    for t in e.trunks:
        _, d = nearest_trunk(pts, t.center, t.radius, t.height)
        best = np.minimum(best, d)
    return best


def drone_clearance(ep):
    e = ep.env
    p = ep.drone_pos
    best = p[:, 2].copy()
    for w in e.walls:
        best = np.minimum(best, nearest_box(p, w.center, np.array(w.size) / 2, w.yaw)[1])
    for t in e.trunks:
        best = np.minimum(best, nearest_trunk(p, t.center, t.radius, t.height)[1])
    for c in e.canopies:
        best = np.minimum(best, nearest_sphere(p, c.center, c.radius)[1])
    return best


def test_companion_walks_around_the_column_and_reaches_its_goal():
    (ep,) = rollout([K_ENV], FollowController())
    assert ep.outcome == Outcome.REACHED
    assert np.linalg.norm(ep.companion_pos[-1] - [12.0, 0.3]) < 0.5
    assert ep.frames < 60 * 30  # 12 m at 0.7 m/s: well under a minute
    assert footprint_clearance(ep).min() >= PR - 1e-9


def test_people_never_end_a_step_inside_an_obstacle():
    eps = rollout([K_ENV, WALL_ENV, CROWD_ENV], FollowController(), max_steps=900)
    for ep in eps:
        assert footprint_clearance(ep).min() >= PR - 1e-9, ep.env.meta


@pytest.mark.parametrize(
    ("spec", "target"),
    [
        (K_ENV, [6.0, 0.4, 2.0]),  # into the column
        (WALL_ENV, [8.0, 0.0, 1.0]),  # through the yawed wall
        (CROWD_ENV, [8.0, -2.0, 1.5]),  # into the canopy
        (K_ENV, [3.0, -1.5, -2.0]),  # into the floor
    ],
)
def test_drone_never_ends_inside_an_obstacle_and_contacts_are_counted(spec, target):
    (ep,) = rollout([spec], Toward(target), max_steps=300)
    clear = drone_clearance(ep)
    assert clear.min() >= RC - 1e-6
    assert ep.contacts >= 1
    assert (ep.contact != 0).sum() >= ep.contacts


def test_drone_contact_with_a_person_pushes_it_out():
    spec = env(drone={"position": [3.0, 0.0, 1.0]})
    (ep,) = rollout([spec], Toward([0.0, 0.0, 1.0]), max_steps=200)
    assert ep.contact.max() & Contact.PERSON
    horiz = np.linalg.norm(ep.drone_pos[:, :2] - ep.companion_pos, axis=1)
    inside = (horiz < PR + RC - 1e-6) & (ep.drone_pos[:, 2] < 1.8 + RC - 1e-6)
    assert not inside.any()


def test_limits_on_acceleration_and_speed():
    (ep,) = rollout([env()], Constant([10.0, -10.0, 0.5]), max_steps=120)
    acc = ep.drone_acc[:-1]
    assert np.abs(acc).max() <= 3.0 + 1e-9
    assert np.linalg.norm(ep.drone_vel, axis=1).max() <= 3.0 + 1e-9
    # the first frame's command is clipped per axis
    np.testing.assert_allclose(acc[0], [3.0, -3.0, 0.5])


def test_ideal_point_mass_integration():
    (ep,) = rollout([env()], Constant([0.3, 0.0, 0.0]), max_steps=30)
    # semi-implicit Euler: v_n = n a dt, x_n = x_0 + a dt^2 n(n+1)/2
    n = np.arange(ep.frames)
    np.testing.assert_allclose(ep.drone_vel[:, 0], 0.3 * DT * n, atol=1e-12)
    np.testing.assert_allclose(ep.drone_pos[:, 0], 0.3 * DT**2 * n * (n + 1) / 2, atol=1e-12)


def test_time_limit_gives_timeout_with_the_exact_number_of_frames():
    spec = env(time_limit=2.0)
    (ep,) = rollout([spec], FollowController())
    assert ep.outcome == Outcome.TIMEOUT
    assert ep.frames == 60 + 1


def test_end_on_contact_ends_with_collision():
    spec = env(
        trunks=[{"center": [6.0, 4.0], "radius": 0.5, "height": 6.0}],
        drone={"position": [3.0, 4.0, 1.0], "velocity": [1.0, 0.0, 0.0]},
        end_on_contact=True,
    )
    (ep,) = rollout([spec], StraightController())
    assert ep.outcome == Outcome.COLLISION
    assert ep.contact[-1] & Contact.OBSTACLE
    # it flew 3 - 0.5 - 0.25 = 2.25 m at 1 m/s
    assert ep.frames - 1 == pytest.approx(2.25 / DT, abs=1.5)


def test_bots_loop_between_start_and_goal():
    spec = env(
        companion={"position": [0.0, 0.0], "goals": [[200.0, 0.0]]},
        bots=[{"start": [0.0, 10.0], "goal": [4.0, 10.0], "speed": 1.0}],
    )
    (ep,) = rollout([spec], FollowController(), max_steps=900)
    x = ep.people_pos[:, 1, 0]
    assert x.max() > 3.4 and x[300:].min() < 0.6  # went there and came back
    assert np.sum(np.diff(np.sign(np.diff(x[::10]))) != 0) >= 2


def test_companion_stands_still_while_waiting_at_a_goal():
    spec = env(
        companion={"position": [0.0, 0.0], "goals": [[3.0, 0.0], [3.0, 3.0]], "wait": [4.0, 0.0]}
    )
    (ep,) = rollout([spec], FollowController())
    assert ep.outcome == Outcome.REACHED
    speed = np.linalg.norm(ep.companion_vel, axis=1)
    near = np.linalg.norm(ep.companion_pos - [3.0, 0.0], axis=1) < 0.5
    arrive = int(np.argmax(near))
    # within the wait (after a short stop) the companion is still
    assert speed[arrive + 30 : arrive + 110].max() < 0.05
    assert ep.frames * DT > 4.0 + 6.0 / 0.7 * 0.9


def test_bounds_keep_the_drone_inside():
    spec = parse_env(
        {
            "drone": {"position": [2.5, 1.0, 1.5]},
            "companion": {"position": [1.0, 1.0], "goals": [[4.0, 4.0]]},
            "bounds": {"min": [0.0, 0.0, 0.0], "max": [5.0, 5.0, 2.5]},
        }
    )
    (ep,) = rollout([spec], Constant([0.0, 3.0, 3.0]), max_steps=200)
    assert ep.contact.max() & Contact.BOUNDS
    assert ep.drone_pos[:, 1].max() <= 5.0 - RC + 1e-9
    assert ep.drone_pos[:, 2].max() <= 2.5 - RC + 1e-9


def test_same_environment_gives_identical_episodes():
    a = rollout([CROWD_ENV], FollowController(), max_steps=400)[0]
    b = rollout([CROWD_ENV], FollowController(), max_steps=400)[0]
    assert np.array_equal(a.drone_pos, b.drone_pos)
    assert np.array_equal(a.people_pos, b.people_pos)


def test_noise_key_changes_the_people_but_not_the_determinism():
    w1 = from_specs([CROWD_ENV], noise_keys=[1])
    w2 = from_specs([CROWD_ENV], noise_keys=[2])
    a = np.zeros((1, 3))
    for _ in range(60):
        w1, w2 = step(w1, a), step(w2, a)
    assert not np.array_equal(w1.people_pos, w2.people_pos)
    assert np.abs(w1.people_pos - w2.people_pos).max() < 0.5  # noise is small


def test_a_batch_gives_exactly_the_episodes_of_single_runs():
    specs = [K_ENV, CROWD_ENV, WALL_ENV, env(time_limit=3.0)]
    batched = rollout(specs, FollowController(), max_steps=500)
    for spec, eb in zip(specs, batched, strict=True):
        (es,) = rollout([spec], FollowController(), max_steps=500)
        assert es.frames == eb.frames
        for name in ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact"):
            assert np.array_equal(getattr(es, name), getattr(eb, name)), name
        assert es.outcome == eb.outcome


def _arrays(obj, prefix=""):
    """Every array of a nested dataclass, by dotted name."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out[prefix + f.name] = v
        elif dataclasses.is_dataclass(v):
            out.update(_arrays(v, f"{prefix}{f.name}."))
    return out


def test_step_is_pure():
    w = from_specs([K_ENV, CROWD_ENV])
    before = {k: v.copy() for k, v in _arrays(w).items()}
    assert "statics.solids.param" in before and "state.drone.pos" in before
    w2 = step(w, np.ones((2, 3)))
    for k, v in _arrays(w).items():
        assert np.array_equal(v, before[k]), k
    assert not np.array_equal(w2.drone_pos, w.drone_pos)


def test_step_refuses_bad_commands():
    w = from_specs([K_ENV])
    with pytest.raises(ValueError, match="shape"):
        step(w, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="not finite"):
        step(w, np.array([[math.nan, 0.0, 0.0]]))
    two = from_specs([K_ENV, K_ENV])
    with pytest.raises(ValueError, match=r"not finite for environments \[1\]"):
        step(two, np.array([[0.0, 0.0, 0.0], [0.0, -math.inf, 0.0]]))
    step(two, np.full((2, 3), 1e308))  # finite, however large: flown (clipped)
    done = two.replace(done=np.array([False, True]))
    step(done, np.array([[0.0, 0.0, 0.0], [math.nan, 0.0, 0.0]]))  # a done one's is never flown
