"""Episodes on disk (nasfm.episodes.store): exact round trip, atomic writes, errors, summary."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from nasfm.config import SimParams
from nasfm.episodes import store
from nasfm.episodes.store import (
    SCHEMA_VERSION,
    StoreError,
    episode_summary,
    load_episode,
    read_episode_table,
    save_episode,
)
from nasfm.sim.episode import Episode
from nasfm.sim.state import Contact, Outcome
from nasfm.world.spec import parse_env

DT = SimParams().dt  # s, the default time step

T = 60
# the drone flies beside the companion at chest height, at these lateral distances (m):
# wholly inside B (score 1), wholly inside A (score 0.5), wholly inside C (score 0)
NEAR, FAR, INSIDE = 1.2, 2.5, 0.3
SEGMENTS = ((0, 30, NEAR), (30, 50, FAR), (50, 60, INSIDE))

ENV = {
    "meta": {"type": "C", "seed": 7, "index": 2},
    "drone": {"position": [0.0, -1.2, 1.2]},
    "companion": {"position": [0.0, 0.0], "goals": [[1.4, 0.0], [6.0, 0.5]]},
    "bots": [
        {"start": [2.0, 3.0], "goal": [2.0, -3.0], "speed": 0.8},
        {"start": [-1.0, 2.0], "goal": [3.0, 2.0]},
    ],
    "walls": [{"center": [3.0, -3.5, 1.0], "size": [3.0, 0.3, 2.0], "yaw": 0.4}],
    "trunks": [{"center": [4.5, 2.5], "radius": 0.25, "height": 3.0}],
    "canopies": [{"center": [4.5, 2.5, 3.8], "radius": 1.2}],
    "time_limit": 60.0,
}


def make_episode(frames: int = T, seed: int | None = 11, env: dict | None = None) -> Episode:
    """A hand-built episode: the companion walks along +x at 0.7 m/s, the drone beside it."""
    rng = np.random.default_rng(0)
    t = np.arange(frames) * DT
    comp = np.column_stack([0.7 * t, np.zeros(frames)])
    lateral = np.empty(frames)
    for a, b, d in SEGMENTS:
        lateral[a:b] = d
    lateral[SEGMENTS[-1][1] :] = INSIDE
    drone_pos = np.column_stack([comp[:, 0], -lateral, np.full(frames, 1.2)])
    bot1 = np.column_stack([np.full(frames, 2.0), 3.0 - 0.8 * t])
    bot2 = np.column_stack([-1.0 + 0.5 * t, np.full(frames, 2.0)])
    people_pos = np.stack([comp, bot1, bot2], axis=1) + rng.normal(0, 1e-3, (frames, 3, 2))
    people_vel = np.gradient(people_pos, DT, axis=0) if frames > 1 else np.zeros_like(people_pos)
    contact = np.zeros(frames, dtype=np.int8)
    contact[40:42] = Contact.OBSTACLE
    contact[45:46] = Contact.OBSTACLE | Contact.FLOOR
    contact[50:60] = Contact.PERSON
    return Episode(
        env=parse_env(env or ENV),
        controller="expert",
        outcome=Outcome.TIMEOUT,
        drone_pos=drone_pos,
        drone_vel=rng.normal(0, 1, (frames, 3)),
        drone_acc=rng.normal(0, 1, (frames, 3)),
        people_pos=people_pos,
        people_vel=people_vel,
        contact=contact,
        seed=seed,
    )


ARRAYS = ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact")


def assert_same_episode(a: Episode, b: Episode) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        assert np.array_equal(x, y), name
    assert a.env == b.env
    assert (a.controller, a.outcome, a.seed) == (b.controller, b.outcome, b.seed)
    assert type(b.outcome) is Outcome


@pytest.fixture
def ep() -> Episode:
    return make_episode()


@pytest.fixture
def saved(tmp_path, ep):
    path = tmp_path / "ep.parquet"
    save_episode(ep, path)
    return path


# ----------------------------------------------------------------------------- round trip


def test_round_trip_is_exact(saved, ep):
    back = load_episode(saved)
    assert_same_episode(ep, back)
    assert np.array_equal(back.metric, ep.metric)


@pytest.mark.parametrize("seed", [None, 0, 2**40])
def test_round_trip_seed(tmp_path, seed):
    ep = make_episode(frames=5, seed=seed)
    save_episode(ep, tmp_path / "e.parquet")
    assert load_episode(tmp_path / "e.parquet").seed == seed


def test_round_trip_companion_only_with_bounds(tmp_path):
    env = {
        "meta": {"type": "Lab"},
        "drone": {"position": [0.5, 0.5, 1.0]},
        "companion": {"position": [1.0, 1.0], "goals": [[4.0, 4.0]], "wait": [3.0]},
        "bounds": {"min": [0.0, 0.0, 0.0], "max": [5.0, 5.0, 2.5]},
    }
    full = make_episode(frames=10, env=env)
    ep = Episode(
        **{
            **{f: getattr(full, f) for f in Episode.__dataclass_fields__},
            "people_pos": full.people_pos[:, :1].copy(),
            "people_vel": full.people_vel[:, :1].copy(),
            "outcome": Outcome.REACHED,
        }
    )
    save_episode(ep, tmp_path / "lab.parquet")
    back = load_episode(tmp_path / "lab.parquet")
    assert_same_episode(ep, back)
    assert back.env.bounds is not None


def test_empty_episode_is_refused_and_nothing_written(tmp_path):
    ep = make_episode(frames=0)
    with pytest.raises(ValueError, match="no frames"):
        save_episode(ep, tmp_path / "empty.parquet")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- schema


def test_table_columns_types_and_metadata(saved, ep):
    table = read_episode_table(saved)
    assert table.num_rows == T
    assert table.schema.field("frame").type == pa.int32()
    assert table.schema.field("contact").type == pa.int8()
    assert table.schema.field("drone_x").type == pa.float64()
    assert table.schema.field("drone_ax").metadata == {b"unit": b"m/s^2"}
    assert np.array_equal(table.column("time").to_numpy(), ep.time)
    assert np.array_equal(table.column("metric").to_numpy(), ep.metric)
    assert np.array_equal(table.column("person2_vy").to_numpy(), ep.people_vel[:, 2, 1])
    meta = table.schema.metadata
    assert meta[b"nasfm.schema_version"] == str(SCHEMA_VERSION).encode()
    assert meta[b"nasfm.controller"] == b"expert"
    assert meta[b"nasfm.outcome"] == b"TIMEOUT"
    assert meta[b"nasfm.seed"] == b"11"
    assert meta[b"nasfm.people"] == b"3"
    assert b"canopies:" in meta[b"nasfm.env"]


def _documented_columns(people: int) -> list[str]:
    """Expand the column table of the module docstring (``drone_x/y/z``, ``person{i}_x``)."""
    names = []
    for line in store.__doc__.splitlines():
        m = re.match(r"``([a-z_{}]+[a-z0-9_/{}]*)``\s", line)
        if not m:
            continue
        stem, _, tail = m.group(1).rpartition("_")
        parts = [m.group(1)] if "/" not in tail else [f"{stem}_{s}" for s in tail.split("/")]
        for p in parts:
            if "{i}" in p:
                names += [p.replace("{i}", str(i)) for i in range(1, people)]
            else:
                names.append(p)
    return names


#: the optional columns of an episode flown under on-board sensing (tests/test_sensed_layer.py)
SENSED = ["sensed_scanned", "sensed_hits", "sensed_detections", "sensed_tracks"]


def test_docstring_lists_every_column(saved, ep, tmp_path):
    written = read_episode_table(saved).column_names
    optional = ["braking", *SENSED]
    assert sorted(_documented_columns(3)) == sorted([*written, *optional])
    braked = dataclasses.replace(ep, braking=np.linspace(0.0, 2.0, ep.frames))
    path = tmp_path / "braked.parquet"
    save_episode(braked, path)
    assert sorted(_documented_columns(3)) == sorted(
        [*read_episode_table(path).column_names, *SENSED]
    )


def test_a_safety_filters_braking_round_trips_and_is_summarised(ep, tmp_path):
    braking = np.zeros(ep.frames)
    braking[[2, 3, 7]] = [0.5, 1.25, 2.0]
    braked = dataclasses.replace(ep, braking=braking)
    save_episode(braked, tmp_path / "b.parquet")
    back = load_episode(tmp_path / "b.parquet")
    np.testing.assert_array_equal(back.braking, braking)
    summary = episode_summary(back)
    assert summary["braked_frames"] == 3 and summary["braking_sum"] == 3.75
    assert "braked_frames" not in episode_summary(ep) and ep.braking is None
    bad = dataclasses.replace(ep, braking=-braking)
    path = tmp_path / "bad.parquet"
    save_episode(bad, path)
    with pytest.raises(StoreError, match=r"column 'braking' row 2: -0.5 is not within 0–"):
        load_episode(path)


# ----------------------------------------------------------------------------- atomic writes


def test_save_leaves_no_temp_files(tmp_path, ep):
    save_episode(ep, tmp_path / "sub" / "ep.parquet")
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["ep.parquet"]


def test_failure_mid_write_leaves_no_file(tmp_path, ep, monkeypatch):
    def broken(table, where, **kwargs):
        with open(where, "wb") as f:
            f.write(b"PAR1 half a file")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(store.writer.pq, "write_table", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_episode(ep, tmp_path / "ep.parquet")
    assert list(tmp_path.iterdir()) == []


def test_failed_overwrite_keeps_the_old_file(saved, ep, monkeypatch):
    def broken(table, where, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(store.writer.pq, "write_table", broken)
    with pytest.raises(KeyboardInterrupt):
        save_episode(make_episode(frames=3), saved)
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]
    assert_same_episode(ep, load_episode(saved))


# ----------------------------------------------------------------------------- errors


def _error(path) -> str:
    with pytest.raises(StoreError) as info:
        load_episode(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ")
    assert "\n" not in msg
    return msg


def _rewrite(path, table: pa.Table) -> None:
    pq.write_table(table, path)


def test_missing_file(tmp_path):
    assert "no such file" in _error(tmp_path / "nope.parquet")


def test_directory(tmp_path):
    assert "not a file" in _error(tmp_path)


@pytest.mark.parametrize("garbage", [b"", b"not parquet at all\n" * 50, b"PAR1" + bytes(300)])
def test_corrupted_file(tmp_path, garbage):
    path = tmp_path / "bad.parquet"
    path.write_bytes(garbage)
    assert "not a Parquet file" in _error(path)


def test_truncated_file(saved):
    data = saved.read_bytes()
    saved.write_bytes(data[: len(data) // 2])
    assert "not a Parquet file" in _error(saved)


def _with_meta(table: pa.Table, **changes: str | None) -> pa.Table:
    meta = dict(table.schema.metadata)
    for key, value in changes.items():
        k = ("nasfm." + key).encode()
        if value is None:
            meta.pop(k)
        else:
            meta[k] = value.encode()
    return table.replace_schema_metadata(meta)


def test_wrong_schema_version(saved):
    _rewrite(saved, _with_meta(read_episode_table(saved), schema_version="99"))
    msg = _error(saved)
    assert "schema version '99' is not supported" in msg
    assert f"reads version {SCHEMA_VERSION}" in msg


def test_not_an_episode_file(tmp_path):
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"a": [1, 2, 3]}), path)
    assert "not a NASFM episode file" in _error(path)


@pytest.mark.parametrize("column", ["drone_vx", "contact", "person2_y"])
def test_missing_column(saved, column):
    table = read_episode_table(saved)
    _rewrite(saved, table.drop_columns([column]))
    assert _error(saved).endswith(f"missing column {column!r}")


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"outcome": "EXPLODED"}, "nasfm.outcome: unknown outcome 'EXPLODED'"),
        ({"seed": "1.5"}, "nasfm.seed: '1.5' is not an integer or null"),
        ({"people": "zero"}, "nasfm.people: 'zero' is not a positive integer"),
        ({"controller": None}, "missing metadata key 'nasfm.controller'"),
        ({"env": "companion: [unclosed"}, "nasfm.env: line 2: not valid YAML"),
        ({"env": "drone: {position: [0, 0, 1]}\n"}, "nasfm.env: companion: missing field"),
    ],
)
def test_bad_metadata(saved, changes, expected):
    _rewrite(saved, _with_meta(read_episode_table(saved), **changes))
    assert expected in _error(saved)


def test_store_error_is_a_value_error():
    assert issubclass(StoreError, ValueError)


def test_save_refuses_inconsistent_shapes(tmp_path, ep):
    bad = Episode(**{**ep.__dict__, "drone_vel": ep.drone_vel[:-1]})
    with pytest.raises(ValueError, match="drone_vel"):
        save_episode(bad, tmp_path / "bad.parquet")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- summary


def test_summary_matches_hand_computation(ep):
    s = episode_summary(ep)
    n_near, n_far, n_inside = 30, 20, 10
    assert s["frames"] == T
    assert s["duration_s"] == pytest.approx(T / 30)
    assert s["mean_metric"] == pytest.approx((n_near * 1.0 + n_far * 0.5) / T, abs=1e-12)
    assert s["contacts"] == 3  # onsets at frames 40, 45 and 50
    assert s["contact_frames"] == 2 + 1 + 10
    kinds = {k: s[f"contact_frames_{k}"] for k in ("obstacle", "floor", "person", "bounds")}
    assert kinds == {"obstacle": 3, "floor": 1, "person": 10, "bounds": 0}
    assert (s["outcome"], s["controller"], s["env_type"]) == ("TIMEOUT", "expert", "C")
    assert s["seed"] == 11
    assert s["people"] == 3
    # the companion's position carries 1 mm of noise: distances agree to a few mm
    mean_d = (n_near * NEAR + n_far * FAR + n_inside * INSIDE) / T
    assert s["mean_distance_m"] == pytest.approx(mean_d, abs=5e-3)
    assert s["min_distance_m"] == pytest.approx(INSIDE, abs=5e-3)
    assert s["time_in_personal_space_s"] == pytest.approx(n_inside / 30)
    assert all(isinstance(v, int | float | str | None) for v in s.values())  # flat: one table row


def test_summary_personal_space_radius(ep):
    assert episode_summary(ep, personal_space_m=2.0)["time_in_personal_space_s"] == (
        pytest.approx(40 / 30)
    )


def test_summary_of_empty_episode():
    s = episode_summary(make_episode(frames=0))
    assert s["frames"] == 0 and s["contacts"] == 0
    assert np.isnan(s["mean_metric"]) and np.isnan(s["mean_distance_m"])
    assert s["time_in_personal_space_s"] == 0.0
