"""Environment generators (SPEC §3): every type builds the situation it is meant to.

The geometry here (segment–circle distance, ray casting, segment crossing) is
written independently of ``nasfm.world.generate`` so that the tests check the
generated files, not the generator's own helpers.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.config import PeopleParams
from nasfm.world.generate import (
    DEFAULT_COUNTS,
    ENV_TYPE_NAMES,
    GENERATORS,
    TYPE_CODES,
    WAIT_RANGE,
    generate,
    generate_many,
    split_specs,
    with_waits,
)
from nasfm.world.spec import (
    ENV_TYPES,
    EnvSpec,
    dump_env,
    load_env,
    parse_env,
)

N = int(os.environ.get("NASFM_TEST_ENVS", "20"))  # indices checked per type (raise for a sweep)
COLLISION_RADIUS = 0.25  # m, the drone's contact sphere (SPEC §2)

PEOPLE = PeopleParams()  # the bodies of SPEC §2


@functools.cache
def _envs(env_type: str, n: int, seed: int) -> tuple[EnvSpec, ...]:
    return tuple(generate(env_type, i, seed) for i in range(n))


def envs(env_type: str, n: int | None = None, seed: int = 0) -> tuple[EnvSpec, ...]:
    """The first ``n`` environments of a type (specs are frozen: sharing them is safe)."""
    return _envs(env_type, N if n is None else n, seed)


# ----------------------------------------------------------------------------- geometry


def seg_point_dist(a, b, p) -> float:
    a, b, p = (np.asarray(v, dtype=float) for v in (a, b, p))
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(a + t * ab - p))


def segments_cross(a, b, c, d) -> bool:
    """Proper intersection of segments ab and cd in the plane."""

    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    return (orient(a, b, c) * orient(a, b, d) < 0) and (orient(c, d, a) * orient(c, d, b) < 0)


def polyline(env):
    return [env.companion.position, *env.companion.goals]


def crosses_path(env, a, b) -> bool:
    pts = polyline(env)
    return any(segments_cross(a, b, p, q) for p, q in zip(pts, pts[1:], strict=False))


def rect_corners(wall):
    cx, cy, _ = wall.center
    hx, hy = wall.size[0] / 2, wall.size[1] / 2
    c, s = math.cos(wall.yaw), math.sin(wall.yaw)
    local = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
    return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in local]


def in_rect(wall, p) -> bool:
    dx, dy = p[0] - wall.center[0], p[1] - wall.center[1]
    c, s = math.cos(wall.yaw), math.sin(wall.yaw)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return abs(lx) <= wall.size[0] / 2 and abs(ly) <= wall.size[1] / 2


def segment_hits_rect(wall, a, b) -> bool:
    corners = rect_corners(wall)
    edges = zip(corners, corners[1:] + corners[:1], strict=True)
    return in_rect(wall, a) or in_rect(wall, b) or any(segments_cross(a, b, p, q) for p, q in edges)


def ray_first_hit(origin, directions, trunks) -> np.ndarray:
    """Distance along each ray ``(k, 2)`` from ``origin (2,)`` to the first trunk it meets."""
    u = np.asarray(directions, dtype=float).reshape(-1, 2)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    rel = np.array([t.center for t in trunks]) - np.asarray(origin, dtype=float)  # (m, 2)
    r = np.array([t.radius for t in trunks])
    t = u @ rel.T  # (k, m) distance along the ray to the closest approach
    off2 = (rel**2).sum(axis=1) - t**2
    hit = (t > 0) & (off2 <= r**2)
    return np.where(hit, t - np.sqrt(np.clip(r**2 - off2, 0, None)), np.inf).min(axis=1)


def heading(env) -> float:
    (x0, y0), (x1, y1) = env.companion.position, env.companion.goals[0]
    return math.atan2(y1 - y0, x1 - x0)


def largest_gap(angles) -> float:
    a = np.sort(np.mod(angles, 2 * math.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2 * math.pi]]))
    return float(gaps.max())


def horizontal(p, q) -> float:
    return math.hypot(p[0] - q[0], p[1] - q[1])


# ----------------------------------------------------------------------------- every type


def test_table_names_every_type():
    assert set(GENERATORS) == set(ENV_TYPE_NAMES) == set(TYPE_CODES) == set(DEFAULT_COUNTS)
    # every file type is generated here but hand-written ones and Real (cut from recordings)
    assert set(ENV_TYPE_NAMES) == set(ENV_TYPES) - {"custom", "Real"}
    assert len(set(TYPE_CODES.values())) == len(TYPE_CODES)
    with pytest.raises(ValueError, match="unknown environment type"):
        generate("Z", 0, 0)
    with pytest.raises(ValueError):
        generate("A", -1, 0)


@pytest.mark.parametrize("env_type", ENV_TYPE_NAMES)
def test_validates_and_round_trips(env_type):
    for i, env in enumerate(envs(env_type)):
        assert env.meta.type == env_type and env.meta.index == i and env.meta.seed == 0
        assert env.meta.name == f"{env_type}-{i:04d}"
        assert parse_env(yaml.safe_load(dump_env(env))) == env


@pytest.mark.parametrize("env_type", ENV_TYPE_NAMES)
def test_deterministic_and_distinct(env_type):
    a = [dump_env(e) for e in envs(env_type, 5)]
    assert a == [dump_env(e) for e in envs(env_type, 5)]
    assert len(set(a)) == 5  # different index, different env
    b = [dump_env(e) for e in envs(env_type, 5, seed=1)]
    assert all(x != y for x, y in zip(a, b, strict=True))
    assert [dump_env(e) for e in generate_many(env_type, 3, 0, start=2)] == a[2:]


def test_with_waits_stands_the_companion_at_every_goal_but_the_last():
    plain = generate("A", 71, 7)
    got = with_waits(plain)
    assert dump_env(got) == dump_env(with_waits(generate("A", 71, 7)))  # a pure function
    wait = got.companion.wait
    assert len(wait) == len(plain.companion.goals) and wait[-1] == 0.0
    assert all(WAIT_RANGE[0] <= w <= WAIT_RANGE[1] for w in wait[:-1])
    assert wait != with_waits(generate("A", 72, 7)).companion.wait
    assert got.meta.name == "A+waits-0071"
    assert got.time_limit == pytest.approx(plain.time_limit + sum(wait))
    # nothing else moved
    assert got.companion.goals == plain.companion.goals and got.bots == plain.bots
    assert parse_env(yaml.safe_load(dump_env(got))).companion.wait == wait  # a valid file still
    with pytest.raises(ValueError, match="Lab-0003: the companion already waits"):
        with_waits(generate("Lab", 3, 7))


def test_split_specs_are_the_splits_environments_in_type_order():
    # C's test set is indices 0-9, its validation set 10-19; Lab's test set 16-31
    got = split_specs(["C", "Lab"], "test", 3, limit=2)
    assert [e.meta.name for e in got] == ["C-0000", "C-0001", "Lab-0016", "Lab-0017"]
    assert dump_env(got[2]) == dump_env(generate("Lab", 16, 3))
    assert [e.meta.index for e in split_specs(["C"], "val", 0)] == list(range(10, 20))
    with pytest.raises(ValueError, match="unknown split"):
        split_specs(["C"], "dev", 0)


@pytest.mark.parametrize("env_type", ENV_TYPE_NAMES)
def test_orientation_and_placement_vary(env_type):
    es = envs(env_type, 30, seed=7)
    assert largest_gap([heading(e) for e in es]) < math.radians(120)
    starts = np.array([e.companion.position for e in es])
    assert starts.std(axis=0).min() > 1.0  # the layout is also moved about


def assert_people_clear(env) -> None:
    """Every person's start and goals 0.6 m from the trunks; the starts 1 m apart."""
    points = [env.companion.position, *env.companion.goals]
    points += [b.start for b in env.bots] + [b.goal for b in env.bots]
    for p in points:
        for t in env.trunks:
            assert horizontal(p, t.center) - t.radius >= 0.6 - 1e-9
    starts = [env.companion.position, *(b.start for b in env.bots)]
    for i, s in enumerate(starts):
        assert all(horizontal(s, t) >= 1.0 - 1e-9 for t in starts[i + 1 :])


@pytest.mark.parametrize("env_type", ENV_TYPE_NAMES)
def test_people_clear_of_obstacles_and_overheads_above_heads(env_type):
    for env in envs(env_type):
        for w in env.walls:  # beams: people walk under them
            assert w.center[2] - w.size[2] / 2 >= 2.0
        for c in env.canopies:
            assert c.center[2] - c.radius >= 1.9
        assert_people_clear(env)
        if env_type != "Collision":  # people pass between columns
            tr = env.trunks
            for i, t in enumerate(tr):
                for u in tr[i + 1 :]:
                    assert horizontal(t.center, u.center) - t.radius - u.radius >= 1.5 - 1e-9


GOALS = {"A": 5, "B": 3, "D": 5, "K": 1, "L": 1, "M": 1, "C": 1, "Lab": 6, "Paths": 5}


@pytest.mark.parametrize("env_type", list(GOALS))
def test_goal_counts(env_type):
    assert {len(e.companion.goals) for e in envs(env_type)} == {GOALS[env_type]}


# ----------------------------------------------------------------------------- per type


@pytest.mark.parametrize("env_type", ["A", "Paths"])
def test_a_goals_close_drone_beside(env_type):
    for env in envs(env_type):
        pts = np.array(polyline(env))
        legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        assert legs.min() >= 2.0 - 1e-3 and legs.max() <= 5.0 + 1e-3
        assert not env.bots and not env.trunks and not env.walls and not env.canopies
        d = horizontal(env.drone.position, env.companion.position)
        z = env.drone.position[2]
        if env_type == "A":
            assert 1.0 - 1e-3 <= d <= math.hypot(2.0, 0.5) + 1e-3 and 2.0 <= z <= 2.5
        else:
            assert d == pytest.approx(2.0, abs=2e-3) and z == 2.0


def test_b_drone_far_at_any_height():
    heights = []
    for env in envs("B"):
        assert 4.0 - 1e-3 <= horizontal(env.drone.position, env.companion.position) <= 10.0 + 1e-3
        heights.append(env.drone.position[2])
    assert 0.5 <= min(heights) < 1.5 and 3.0 < max(heights) <= 4.0


def test_d_bots_cross_the_companion_path():
    for env in envs("D"):
        assert 4 <= len(env.bots) <= 6
        for b in env.bots:
            assert 0.5 <= b.speed <= 1.2
            assert crosses_path(env, b.start, b.goal)
        assert horizontal(env.drone.position, env.companion.position) >= 4.0 - 1e-3


def test_k_column_blocks_the_straight_line():
    sides = set()
    for env in envs("K"):
        (t,) = env.trunks
        a, g = env.companion.position, env.companion.goals[0]
        assert 10.0 - 1e-3 <= horizontal(a, g) <= 16.0 + 1e-3
        assert 0.3 <= t.radius <= 0.8 and t.height > env.drone.position[2] + 1.0
        assert seg_point_dist(a, g, t.center) < t.radius + PEOPLE.radius
        assert seg_point_dist(a, g, t.center) > 0.0  # shifted, not dead centre
        cross = (g[0] - a[0]) * (t.center[1] - a[1]) - (g[1] - a[1]) * (t.center[0] - a[0])
        sides.add(cross > 0)
    assert sides == {True, False}  # sometimes left, sometimes right


def split_l(env):
    """The blocking column and the two bridge columns of an L/M bridge."""
    (beam,) = env.walls
    bridge = [t for t in env.trunks if in_rect(beam, t.center)]
    (column,) = [t for t in env.trunks if t not in bridge]
    return column, bridge, beam


def test_l_bridge_over_the_path_before_the_column():
    for env in envs("L"):
        column, bridge, beam = split_l(env)
        a, g = env.companion.position, env.companion.goals[0]
        assert seg_point_dist(a, g, column.center) < column.radius + PEOPLE.radius
        bottom = beam.center[2] - beam.size[2] / 2
        assert PEOPLE.height < 2.0 <= bottom <= 2.6 and 0.3 <= beam.size[2] <= 0.6
        # the drone passes below (bottom ≥ 2 m) or above (the columns end at the beam's top)
        assert all(t.height == pytest.approx(bottom + beam.size[2], abs=2e-3) for t in bridge)
        assert segment_hits_rect(beam, a, g)  # the beam crosses the companion's straight path
        p, q = bridge
        assert horizontal(p.center, q.center) - p.radius - q.radius >= 3.5 - 1e-3
        assert segments_cross(a, g, p.center, q.center)  # one column on each side
        for t in bridge:  # the bridge columns leave the straight path free
            assert seg_point_dist(a, g, t.center) >= t.radius + PEOPLE.radius
        # in front of the column: nearer the companion's start
        mid = np.mean([p.center, q.center], axis=0)
        assert horizontal(a, mid) < horizontal(a, column.center)


def test_m_columns_and_bridges():
    totals = []
    for env in envs("M"):
        assert len(env.walls) >= 1  # at least one bridge
        bridged = {id(t) for w in env.walls for t in env.trunks if in_rect(w, t.center)}
        assert len(bridged) == 2 * len(env.walls)
        n_obstacles = len(env.walls) + len(env.trunks) - len(bridged)
        assert n_obstacles >= 2
        totals.append(n_obstacles)
        a, g = env.companion.position, env.companion.goals[0]
        assert 15.0 - 1e-3 <= horizontal(a, g) <= 20.0 + 1e-3
        for t in env.trunks:  # every obstacle near the path
            assert seg_point_dist(a, g, t.center) < 6.0
    assert max(totals) >= 4


def test_c_trees_and_bots():
    for env in envs("C"):
        assert 5 <= len(env.trunks) == len(env.canopies) <= 12
        for t, c in zip(env.trunks, env.canopies, strict=True):
            assert c.center[:2] == pytest.approx(t.center, abs=1e-9)
            assert c.center[2] >= t.height  # the crown's centre above the trunk's top
            assert c.center[2] - c.radius < t.height  # the trunk reaches into the crown
            assert c.center[2] - c.radius >= 1.9 and 0.8 <= c.radius <= 2.0
            assert 0.15 <= t.radius <= 0.4
        assert 4 <= len(env.bots) <= 6
        assert all(crosses_path(env, b.start, b.goal) for b in env.bots)
        a, g = env.companion.position, env.companion.goals[0]
        assert 15.0 - 1e-3 <= horizontal(a, g) <= 20.0 + 1e-3


def test_lab_everything_inside_the_room():
    for env in envs("Lab"):
        lo, hi = np.array(env.bounds.min), np.array(env.bounds.max)
        assert hi - lo == pytest.approx([5.0, 5.0, 2.5]) and lo[2] == 0.0
        comp = env.companion
        assert comp.goals_hidden and len(comp.wait) == 6
        assert all(2.0 <= w <= 8.0 for w in comp.wait)
        for p in [comp.position, *comp.goals]:
            assert np.all(np.asarray(p) >= lo[:2] + 0.7 - 1e-9)
            assert np.all(np.asarray(p) <= hi[:2] - 0.7 + 1e-9)
        (pole,) = env.trunks
        assert 0.05 <= pole.radius <= 0.15 and pole.height == 2.5
        assert np.all(np.asarray(pole.center) - pole.radius > lo[:2])
        assert np.all(np.asarray(pole.center) + pole.radius < hi[:2])
        d = np.asarray(env.drone.position)
        assert np.all(d > lo) and np.all(d < hi) and 0.8 <= d[2] <= 2.0
        walk = np.linalg.norm(np.diff(np.array(polyline(env)), axis=0), axis=1).sum() / 0.7
        assert sum(comp.wait) + walk < env.time_limit <= 200


def test_collision_drone_flies_into_a_column():
    for env in envs("Collision"):
        assert env.end_on_contact
        p, v = np.asarray(env.drone.position), np.asarray(env.drone.velocity)
        speed = math.hypot(v[0], v[1])
        assert v[2] == 0.0 and 0.2 - 1e-3 <= speed <= 1.5 + 1e-3 and 0.8 <= p[2] <= 2.5
        assert all(t.height > p[2] + COLLISION_RADIUS for t in env.trunks)
        free = min(horizontal(p, t.center) - t.radius for t in env.trunks)
        assert 2.0 - 1e-3 <= free <= 4.0 + 1e-3
        (hit,) = ray_first_hit(p[:2], v[:2], env.trunks)
        assert hit < 15.0 and hit / speed < env.time_limit
        angles = np.linspace(0, 2 * math.pi, 3600, endpoint=False)  # a dense field all round
        rays = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        assert ray_first_hit(p[:2], rays, env.trunks).max() < 15.0
        # the companion stays far from the field and does not arrive before the contact
        c, g = env.companion.position, env.companion.goals[0]
        assert min(horizontal(c, t.center) for t in env.trunks) > 20.0
        assert horizontal(c, g) / 0.7 > env.time_limit


# ----------------------------------------------------------------------------- CLI


runner = CliRunner()


def test_cli_generate_is_byte_identical(tmp_path):
    args = ["env", "generate", "--type", "K", "--count", "3", "--seed", "0", "--out"]
    r = runner.invoke(app, [*args, str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == ["K-0000.yaml", "K-0001.yaml", "K-0002.yaml"]
    assert runner.invoke(app, [*args, str(tmp_path / "b")]).exit_code == 0
    for name in files:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert load_env(tmp_path / "a" / "K-0001.yaml") == generate("K", 1, 0)


def test_cli_generate_all_and_bad_type(tmp_path):
    r = runner.invoke(app, ["env", "generate", "-t", "all", "-n", "1", "-o", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert sorted(p.stem for p in tmp_path.iterdir()) == sorted(f"{t}-0000" for t in ENV_TYPE_NAMES)
    r = runner.invoke(app, ["env", "generate", "-t", "Q", "-o", str(tmp_path)])
    assert r.exit_code == 2


def test_cli_validate(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(dump_env(generate("K", 0, 0)))
    data = yaml.safe_load(dump_env(generate("K", 1, 0)))
    data["trunks"][0]["radius"] = -0.5
    negative = tmp_path / "negative.yaml"
    negative.write_text(yaml.safe_dump(data))
    data = yaml.safe_load(dump_env(generate("K", 2, 0)))
    data["drone"]["colour"] = "red"
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text(yaml.safe_dump(data))

    r = runner.invoke(app, ["env", "validate", str(good)])
    assert r.exit_code == 0 and r.stdout.strip() == f"ok {good}"

    r = runner.invoke(app, ["env", "validate", str(negative), str(good), str(unknown)])
    assert r.exit_code == 1
    assert r.stdout.strip() == f"ok {good}"  # every file is checked
    errors = r.stderr.strip().splitlines()
    assert len(errors) == 2
    assert str(negative) in errors[0] and "trunks[0].radius" in errors[0]
    assert str(unknown) in errors[1] and "drone.colour" in errors[1] and "unknown key" in errors[1]


@pytest.mark.parametrize("cmd", [["env"], ["env", "generate"], ["env", "validate"]])
def test_cli_help(cmd):
    r = runner.invoke(app, [*cmd, "--help"])
    assert r.exit_code == 0 and "Usage" in r.stdout


@pytest.mark.parametrize("env_type", ["K", "L"])
def test_passers_by_sets_add_crossing_bots_and_keep_the_rules(env_type):
    """``passers_by``: a set of its own, each layout with 4–6 bots crossing the companion's
    path; the people stay clear of the obstacles and of each other as in every set."""
    plain = envs(env_type)
    crowded = [generate(env_type, i, 0, passers_by=True) for i in range(N)]
    assert [e.meta.name for e in crowded[:2]] == [f"{env_type}+passers-0000",
                                                 f"{env_type}+passers-0001"]  # fmt: skip
    assert crowded[3] == generate(env_type, 3, 0, passers_by=True)
    for env, other in zip(crowded, plain, strict=True):
        assert env.meta.type == env_type and env.companion != other.companion
        assert 4 <= len(env.bots) <= 6
        assert all(crosses_path(env, b.start, b.goal) for b in env.bots)
        assert_people_clear(env)
    # a layout with bots of its own keeps them: none are added on top
    assert all(4 <= len(generate("D", i, 0, passers_by=True).bots) <= 6 for i in range(N))
