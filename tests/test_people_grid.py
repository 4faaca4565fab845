"""The people's cell grid gives exactly the all-pairs social force within the cut-off.

Crowds are stepped with ``PeopleParams.neighbours`` = "grid", "all_pairs" and "auto" and must
agree bit for bit (the grid sums the same pairs in the same order): random crowds over many
cells, people on cell borders and at the cut-off distance, coincident people, clusters with
empty cells between them, padded and masked people, and a batch against its environments
stepped one at a time. The cut-offs themselves drop no more than ``force_tolerance``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nasfm.config import PeopleParams, SimParams
from nasfm.sim.engine import step
from nasfm.sim.people import people_args
from nasfm.sim.people_grid import GRID_MIN_CELLS, GRID_MIN_PEOPLE, build_grid, neighbours
from nasfm.sim.state import WorldBatch, from_specs, take
from nasfm.world.spec import EnvSpec

MODES = ("grid", "all_pairs", "auto")
CUT = PeopleParams().person_cutoff


def _params(mode: str, **people) -> SimParams:
    return SimParams(people=PeopleParams(neighbours=mode, **people))


def _spec(n_bots: int, rng: np.random.Generator, trunks: int = 0) -> EnvSpec:
    u = rng.uniform
    return EnvSpec.model_validate({
        "drone": {"position": [0.0, 0.0, 2.0]},
        "companion": {"position": [u(-3, 3), u(-3, 3)], "goals": [[u(-4, 4), u(-4, 4)]]},
        "bots": [{"start": [u(-4, 4), u(-4, 4)], "goal": [u(-4, 4), u(-4, 4)], "speed": u(0.5, 1.3)}
                 for _ in range(n_bots)],
        "trunks": [{"center": [u(6, 30) * rng.choice([-1, 1]), u(-30, 30)], "radius": 0.4,
                    "height": 3.0}
                   for _ in range(trunks)],
        "time_limit": 30.0,
    })  # fmt: skip


def _world(counts, rng, params, trunks: int = 0) -> WorldBatch:
    """A batch with ``counts[b]`` bots in env b, people moving in random directions."""
    world = from_specs([_spec(n, rng, trunks) for n in counts], params=params)
    vel = rng.normal(size=world.people_vel.shape) * 0.8
    return world.replace(people_vel=np.where(world.people_mask[..., None], vel, 0.0))


def _placed(world: WorldBatch, pos: np.ndarray) -> WorldBatch:
    """``world`` with its present people moved to ``pos`` (padding left as it is)."""
    keep = world.people_mask[..., None]
    return world.replace(people_pos=np.where(keep, pos, world.people_pos))


def _stepped(world: WorldBatch, steps: int = 3, **people) -> dict[str, WorldBatch]:
    out = {}
    for mode in MODES:
        params = _params(mode, **people)
        w = world
        for _ in range(steps):
            w = step(w, np.zeros((w.batch_size, 3)), params)
        out[mode] = w
    return out


def _assert_same(worlds: dict[str, WorldBatch]) -> None:
    ref = worlds["all_pairs"]
    for mode, w in worlds.items():
        for name in ("people_pos", "people_vel", "people_target", "drone_pos", "goal_index"):
            np.testing.assert_array_equal(getattr(w, name), getattr(ref, name),
                                          err_msg=f"{mode}: {name}")  # fmt: skip


def _in_index_order(pos: np.ndarray, mask: np.ndarray, b: int, p: int, cut2: float) -> list[int]:
    d = pos[b, :, :] - pos[b, p, :]
    near = (d[:, 0] ** 2 + d[:, 1] ** 2 < cut2) & mask[b]
    near[p] = False
    return np.flatnonzero(near).tolist()


# ----------------------------------------------------------------------------- the step


def test_random_crowds_over_many_cells_step_alike_in_every_mode():
    rng = np.random.default_rng(0)
    counts = [int(c) for c in rng.integers(48, 70, size=12)]
    world = _world(counts, rng, _params("grid"), trunks=3)
    side = np.array(counts, float)[:, None, None] ** 0.5 * 10.0  # 0.01 people per m²
    pos = rng.uniform(-0.5, 0.5, size=world.people_pos.shape) * side
    worlds = _stepped(_placed(world, pos))
    _assert_same(worlds)
    # the crowds were big and wide enough for auto to build the grid
    pp = people_args(_params("auto"))
    built = [build_grid(b, world.people_pos, world.people_mask, pp)[0] for b in range(12)]
    assert sum(built) == 0  # before the move: all within a few metres, all pairs
    moved = _placed(world, pos)
    built = [build_grid(b, moved.people_pos, moved.people_mask, pp)[0] for b in range(12)]
    assert all(built) and min(counts) >= GRID_MIN_PEOPLE


def test_people_on_cell_borders_and_at_the_cut_off_distance():
    rng = np.random.default_rng(1)
    world = _world([59] * 4, rng, _params("grid"))
    pos = np.zeros(world.people_pos.shape)
    # env 0: a lattice one cut-off apart (every neighbour at the cut-off, on the borders)
    g = np.arange(60)
    pos[0] = np.stack([(g % 8) * CUT, (g // 8) * CUT], axis=1) - 20.0
    # env 1: pairs just inside, at and just beyond the cut-off, in random directions
    centres = rng.uniform(-60, 60, size=(20, 2))
    for i in range(20):
        a = rng.uniform(0, 2 * math.pi)
        r = CUT * (1.0 + (-1e-12, 0.0, 1e-12)[i % 3])
        pos[1, 3 * i] = centres[i]
        pos[1, 3 * i + 1] = centres[i] + r * np.array([math.cos(a), math.sin(a)])
        pos[1, 3 * i + 2] = centres[i] - r * np.array([math.sin(a), -math.cos(a)])
    # env 2: lattice spacings a hair off the cut-off either way, offset from the origin
    pos[2] = np.stack([(g % 10) * CUT * (1 - 1e-15), (g // 10) * CUT * (1 + 1e-15)], axis=1)
    pos[2] += 1234.5678
    # env 3: coincident people, in a few heaps
    pos[3] = rng.uniform(-30, 30, size=(6, 2))[g % 6]
    _assert_same(_stepped(_placed(world, pos), steps=1))
    _assert_same(_stepped(_placed(world, pos), steps=4))


def test_clusters_far_apart_leave_empty_cells_and_widen_them():
    rng = np.random.default_rng(2)
    world = _world([63, 50], rng, _params("grid"))
    pos = rng.normal(size=world.people_pos.shape) * 3.0
    pos[:, ::3] += [500.0, -300.0]  # a third of each crowd far off
    pos[1, 1::3] += [-2e5, 7e4]  # cells widened: at most 4 per person
    _assert_same(_stepped(_placed(world, pos)))
    pp = people_args(_params("grid"))
    on, buf, (nx, ny, P) = build_grid(1, pos, world.people_mask, pp)
    assert on == 1 and nx * ny <= 4 * 51 + 16 and len(buf) == 3 * P + nx * ny + 1


def test_padding_and_masked_people_change_nothing():
    rng = np.random.default_rng(3)
    counts = [60, 0, 25, 55, 3]
    world = _world(counts, rng, _params("grid"))
    pos = rng.uniform(-40, 40, size=world.people_pos.shape)
    world = _placed(world, pos)
    pad = ~world.people_mask
    assert pad.any()
    junk = world.replace(people_pos=np.where(pad[..., None], 1e6, world.people_pos))
    a, b = _stepped(world), _stepped(junk)
    _assert_same(a)
    _assert_same(b)
    for mode in MODES:
        keep = world.people_mask
        np.testing.assert_array_equal(a[mode].people_pos[keep], b[mode].people_pos[keep])
        np.testing.assert_array_equal(a[mode].people_vel[keep], b[mode].people_vel[keep])


def test_a_batch_steps_each_environment_as_it_steps_alone():
    rng = np.random.default_rng(4)
    world = _world([60, 10, 48, 59], rng, _params("grid"))
    world = _placed(world, rng.uniform(-35, 35, size=world.people_pos.shape))
    params = _params("auto")
    batch = step(step(world, np.zeros((4, 3)), params), np.zeros((4, 3)), params)
    for b in range(4):
        one = take(world, [b])
        one = step(step(one, np.zeros((1, 3)), params), np.zeros((1, 3)), params)
        n = one.people_pos.shape[1]
        np.testing.assert_array_equal(one.people_pos[0], batch.people_pos[b, :n])
        np.testing.assert_array_equal(one.people_vel[0], batch.people_vel[b, :n])


# ----------------------------------------------------------------------------- the lists


@pytest.mark.parametrize("spread", [5.0, 40.0, 400.0])
def test_neighbour_lists_are_the_people_within_the_cut_off_in_index_order(spread):
    rng = np.random.default_rng(int(spread))
    B, P = 6, 70
    pos = rng.uniform(-spread, spread, size=(B, P, 2))
    pos[:, 10:20] = pos[:, :10]  # coincident
    pos[:, 20:30] = pos[:, :10] + [CUT, 0.0]  # at the cut-off
    mask = rng.random((B, P)) < 0.8
    pp = people_args(_params("grid"))
    for mode in ("grid", "all_pairs"):
        pp = people_args(_params(mode))
        for b in range(B):
            grid = build_grid(b, pos, mask, pp)
            assert grid[0] == (mode == "grid")
            for p in np.flatnonzero(mask[b]):
                m = neighbours(b, p, pos, mask, pp[11], grid)
                got = grid[1][2 * P : 2 * P + m].tolist()
                assert got == _in_index_order(pos, mask, b, p, pp[11])


def test_auto_builds_the_grid_only_for_big_wide_crowds():
    pp = people_args(_params("auto"))
    P = GRID_MIN_PEOPLE
    mask = np.ones((1, P), bool)
    line = np.zeros((1, P, 2))
    line[0, :, 0] = np.arange(P) * CUT * 2  # P cells in a row
    assert build_grid(0, line, mask, pp)[0] == 1
    assert build_grid(0, line[:, :-1], mask[:, :-1], pp)[0] == 0  # one person short
    heap = line * 1e-3  # everybody in one cell
    assert build_grid(0, heap, mask, pp)[0] == 0 and GRID_MIN_CELLS > 1
    nan = line.copy()
    nan[0, 3] = np.nan
    assert build_grid(0, nan, mask, people_args(_params("grid")))[0] == 0


# ----------------------------------------------------------------------------- the cut-offs


def test_the_cut_offs_are_where_the_pushes_fall_to_the_tolerance():
    pp = PeopleParams()
    push = pp.a_person * math.exp((2 * pp.radius - pp.person_cutoff) / pp.b_person)
    assert push == pytest.approx(pp.force_tolerance, rel=1e-9)
    wall = pp.a_obstacle * math.exp((pp.radius - pp.obstacle_cutoff) / pp.b_obstacle)
    assert wall == pytest.approx(pp.force_tolerance, rel=1e-9)
    assert PeopleParams(a_person=0.0).person_cutoff == 0.0
    assert PeopleParams(a_obstacle=0.0).obstacle_cutoff == 0.0


def test_two_people_push_each_other_only_inside_the_cut_off():
    spec = _spec(1, np.random.default_rng(5))
    world = from_specs([spec] * 3)
    pos = np.zeros(world.people_pos.shape)
    pos[:, 0] = world.people_pos[:, 0]
    pos[:, 1] = pos[:, 0] + [[CUT * (1 - 1e-9), 0.0], [CUT * (1 + 1e-9), 0.0], [100.0, 0.0]]
    world = world.replace(people_pos=pos, people_vel=np.zeros(pos.shape))
    for mode in MODES:
        out = step(world, np.zeros((3, 3)), _params(mode, noise=0.0))
        alone = out.people_vel[2, 0]
        assert out.people_vel[0, 0, 0] < alone[0]  # pushed away from the other, toward -x
        np.testing.assert_array_equal(out.people_vel[1, 0], alone)


def test_what_the_cut_offs_drop_is_below_the_tolerance():
    rng = np.random.default_rng(6)
    world = _world([40, 40, 40], rng, _params("all_pairs"), trunks=12)
    world = _placed(world, rng.uniform(-25, 25, size=world.people_pos.shape))
    tol = PeopleParams().force_tolerance
    cut = step(world, np.zeros((3, 3)), _params("auto"))
    full = step(world, np.zeros((3, 3)), _params("all_pairs", force_tolerance=1e-200))
    assert PeopleParams(force_tolerance=1e-200).person_cutoff > 100.0
    moved = np.abs(cut.people_vel - full.people_vel).max(axis=-1)[world.people_mask]
    dt = SimParams().dt
    assert moved.max() > 0.0  # some pushes were dropped
    assert moved.max() <= (40 + 12) * tol * dt * 1.001
