"""The world sensed on board (sim/local_map.py, sim/onboard.py, control/sensed.py): the local
memory keeps what left the field of view and moves it with the odometry, exactly; the sensed
expert avoids an obstacle its map lacks while the privileged one on that map hits it; the
sensed world of a batch is each environment's alone; the conditions name it."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from nasfm.control import make_controller
from nasfm.sim import local_map as LM
from nasfm.sim.conditions import (
    IDEAL,
    PRESETS,
    ConditionFlags,
    Conditions,
    parse_conditions,
    resolve_conditions,
)
from nasfm.sim.onboard import Onboard
from nasfm.sim.range_sensor import RangeSensorParams, yaw_rotation
from nasfm.sim.rollout import rollout
from nasfm.sim.sensing import ObstacleSource, PeopleSource, SensingParams
from nasfm.sim.state import Contact, from_specs, take
from nasfm.world.generate import generate
from nasfm.world.geometry import BOX, solids_of
from nasfm.world.spec import EnvSpec

PARAMS = LM.LocalMapParams(voxel=0.5, capacity=4, horizon=1.0, keep_range=5.0, ground=0.15)


def _update(memory, points, pos, yaw, t):
    pts = np.asarray(points, dtype=float).reshape(1, -1, 3)
    return LM.map_update(PARAMS, memory, pts, np.array([pos], float), yaw_rotation([yaw]), [t])


def test_the_memory_keeps_a_cell_out_of_view_and_moves_it_with_the_odometry():
    m = _update(LM.map_initial(PARAMS, 1), [[2.1, 0.2, 0.1]], (1.0, 0.0, 1.0), 0.0, 0.0)
    # the return at (3.1, 0.2, 1.1) in the odometry frame: the cell [3, 3.5] x [0, 0.5] x [1, 1.5]
    np.testing.assert_array_equal(m.cells[0, m.valid[0]], [[3.25, 0.25, 1.25]])
    # a scan with no return (the cell is out of view): kept; seen from a pure translation
    m = _update(m, [[np.nan, 0.0, 0.0]], (1.5, -1.0, 1.0), 0.0, 0.5)
    assert m.count.tolist() == [1]
    body = LM.body_points(m, [[1.5, -1.0, 1.0]], yaw_rotation([0.0]))
    np.testing.assert_array_equal(body[0, m.valid[0]], [[1.75, 1.25, 0.25]])
    # a pure rotation by 90 degrees: (x, y) in the body frame becomes (y, -x)
    body = LM.body_points(m, [[1.0, 0.0, 1.0]], yaw_rotation([np.pi / 2]))
    np.testing.assert_allclose(body[0, m.valid[0]], [[0.25, -2.25, 0.25]], atol=1e-12)
    # seen again it is refreshed, not doubled; unseen past the horizon it is forgotten
    m = _update(m, [[2.2, 0.3, 0.2]], (1.0, 0.0, 1.0), 0.0, 0.9)
    assert m.count.tolist() == [1] and m.stamp[0, m.valid[0]].tolist() == [0.9]
    assert _update(m, [[np.inf, 0, 0]], (1.0, 0.0, 1.0), 0.0, 1.95).count.tolist() == [0]
    # beyond keep_range of the estimate it is forgotten at once
    assert _update(m, [[np.inf, 0, 0]], (-2.5, 0.0, 1.0), 0.0, 1.0).count.tolist() == [0]


def test_the_memory_drops_the_floor_takes_the_nearest_and_evicts_the_oldest():
    floor = [[1.0, 0.0, -0.95]]  # at height 0.05 in the odometry frame: the floor
    m = _update(LM.map_initial(PARAMS, 1), floor, (0.0, 0.0, 1.0), 0.0, 0.0)
    assert m.count.tolist() == [0]
    old = [[0.1, 0.1, 0.1], [0.6, 0.1, 0.1], [1.1, 0.1, 0.1]]  # three cells at t = 0
    m = _update(m, old, (0.0, 0.0, 1.0), 0.0, 0.0)
    # at t = 0.5, nearest first: 1.1 refreshes its cell; 2.1 takes the free slot; 3.1 and 4.1
    # evict the two cells seen longest ago (0.25, 0.75); 4.6 finds every slot seen in this scan
    new = [[4.6, 0.1, 0.1], [4.1, 0.1, 0.1], [1.1, 0.1, 0.1], [2.1, 0.1, 0.1], [3.1, 0.1, 0.1]]
    m = _update(m, new, (0.0, 0.0, 1.0), 0.0, 0.5)
    assert sorted(m.cells[0, m.valid[0], 0].tolist()) == [1.25, 2.25, 3.25, 4.25]
    assert (m.stamp[0] == 0.5).all()


def _spec(trunk: bool) -> EnvSpec:
    """The companion walks 9 m along x; the drone beside it at -0.9 m meets a trunk at x = 4."""
    d = {"drone": {"position": [0.0, -0.9, 2.2]},
         "companion": {"position": [0.0, 0.0], "goals": [[9.0, 0.0]], "speed": 0.8},
         "time_limit": 8.0}  # fmt: skip
    if trunk:
        d["trunks"] = [{"center": [4.0, -0.8], "radius": 0.3, "height": 4.0}]
    return EnvSpec.model_validate(d)


class OnMap:
    """A controller shown another map than the one the simulator flies (the others as they are)."""

    def __init__(self, inner, map_spec: EnvSpec) -> None:
        self.inner, self.name, self.solids = inner, inner.name, solids_of([map_spec])

    def plan_with(self, flight) -> None:
        self.inner.plan_with(flight)

    def _shown(self, world):
        return world.replace(statics=dataclasses.replace(world.statics, solids=self.solids))

    def reset(self, world) -> None:
        self.inner.reset(self._shown(world))

    def act(self, world):
        return self.inner.act(self._shown(world))


class NoTrunk(OnMap):
    """A controller that counts the frames it is shown and checks that no trunk is among them."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.frames = inner, inner.name, 0

    def act(self, world):
        assert (world.solids.kind == BOX).all() and not world.solids.has_bounds.any()
        self.frames += 1
        return self.inner.act(world)

    def _shown(self, world):
        return world


def test_the_sensed_expert_avoids_an_obstacle_its_map_lacks():
    full, omitting = _spec(True), _spec(False)
    (blind,) = rollout([full], OnMap(make_controller("expert"), omitting))
    assert np.any(blind.contact & Contact.OBSTACLE)  # planned through the trunk it was not shown
    sensed = NoTrunk(make_controller("expert-sensed"))
    (seen,) = rollout([full], sensed, conditions=parse_conditions(sensing="exact+seen"))
    assert sensed.frames == len(seen.drone_pos) - 1  # shown boxes of the memory, never the trunk
    assert not seen.contact.any()
    assert seen.drone_pos[-1, 0] > 5.0  # it went past the trunk with the companion


def test_the_sensed_world_holds_the_memory_and_the_tracks_not_the_map():
    specs = [generate(t, 0, 0) for t in ("Collision", "Lab")]
    world = from_specs(specs)
    sensing = PRESETS["ardrone+onboard+seen"].sensing
    seen = Onboard(sensing, 2).sense(world, world)
    s = seen.solids
    assert (s.kind == BOX).all() and not s.has_bounds.any()
    assert (s.count > 0).all() and (s.count <= sensing.memory.capacity).all()
    np.testing.assert_array_equal(s.param[0, : s.count[0], 3:6], 0.5 * sensing.memory.voxel)
    P = 1 + sensing.tracker.max_tracks
    assert seen.people_pos.shape == (2, P, 2) and seen.people_mask.shape == (2, P)
    np.testing.assert_array_equal(seen.people_pos[:, 0], world.people_pos[:, 0])  # the tag fix
    assert not seen.people_mask[:, 1:].any()  # no track is confirmed on the first frame


def test_batch_equals_single_under_on_board_sensing():
    specs = [generate(t, 1, 0).model_copy(update={"time_limit": 2.0}) for t in ("C", "Lab", "K")]
    cond = PRESETS["ardrone+onboard+seen"]
    together = rollout(specs, make_controller("asfm"), conditions=cond)
    for spec, ep in zip(specs, together, strict=True):
        (alone,) = rollout([spec], make_controller("asfm"), conditions=cond)
        np.testing.assert_array_equal(alone.drone_pos, ep.drone_pos)
    world = from_specs(specs)
    both, one = Onboard(cond.sensing, 3), Onboard(cond.sensing, 1)
    a, b = both.sense(world, world), one.sense(take(world, [1]), take(world, [1]))
    n = int(b.solids.count[0])
    assert a.solids.count[1] == n
    np.testing.assert_array_equal(a.solids.param[1, :n], b.solids.param[0, :n])


def test_the_conditions_name_the_on_board_sensing_and_refuse_bad_values():
    for name in ("ardrone+onboard+seen", "quadrotor+mocap+gusts+seen"):
        c = PRESETS[name]
        assert c.sensing.obstacles is ObstacleSource.RANGE
        assert c.sensing.people is PeopleSource.CAMERA
        assert Conditions.model_validate(json.loads(json.dumps(c.model_dump(mode="json")))) == c
        assert resolve_conditions(ConditionFlags(name)).conditions == c
        assert "range sensor + people tracked" in c.label
    base = PRESETS["ardrone+onboard"]
    assert base.sensing.obstacles is ObstacleSource.MAP and "range" not in base.label
    over = parse_conditions("ardrone+onboard+seen", sensing="onboard")  # a flag over a preset
    assert over == base
    assert parse_conditions("ardrone", "onboard+seen") == PRESETS["ardrone+onboard+seen"]
    assert not IDEAL.sensing.on_board
    with pytest.raises(ValueError, match=r"unknown sensing 'onboard\+sen': use one of .*\+seen"):
        parse_conditions(sensing="onboard+sen")
    with pytest.raises(ValueError, match="people_frame must be drone"):
        SensingParams(people="camera")
    with pytest.raises(ValueError, match="h_rays"):
        SensingParams(range_sensor=RangeSensorParams(h_rays=0))
