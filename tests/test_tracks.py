"""Real people in the simulator: recorded tracks are followed exactly, and still get touched."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from nasfm.control import make_controller
from nasfm.sim.engine import step
from nasfm.sim.flight import ARDroneFlight
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Contact, from_specs
from nasfm.world.spec import EnvFileError, dump_env, load_env, parse_env
from test_store import assert_same_episode

DT = 1.0 / 30.0


def _walk(t: np.ndarray) -> np.ndarray:
    """A curved walk sampled at ``t`` (s): 1.0 m/s along x, a slow sway in y."""
    return np.column_stack([1.0 * t, 0.5 * np.sin(0.4 * t)])


def _env(time_limit: float = 4.0, bot_through_drone: bool = False) -> dict:
    t_c = np.linspace(0.0, 3.0, 17)  # 5.3 Hz samples, not the frame clock
    comp = _walk(t_c)
    t_b = np.array([0.0, 1.0, 2.5])
    bot = (np.array([[4.0, 3.0], [4.0, 1.0], [4.0, -2.0]]) if not bot_through_drone
           else np.array([[4.0, 2.0], [4.0, 0.0], [4.0, -3.0]]))  # fmt: skip
    return {
        "meta": {"type": "K", "name": "tracked"},
        "drone": {
            "position": [4.0 if bot_through_drone else 0.0, 0.0 if bot_through_drone else -1.2, 1.2]
        },  # fmt: skip
        "companion": {
            "position": comp[0].tolist(),
            "goals": [comp[-1].tolist()],
            "track": {"times": t_c.tolist(), "positions": comp.tolist()},
        },  # fmt: skip
        "bots": [
            {
                "start": bot[0].tolist(),
                "goal": bot[-1].tolist(),
                "track": {"times": t_b.tolist(), "positions": bot.tolist()},
            },  # fmt: skip
            {"start": [-3.0, 3.0], "goal": [3.0, 3.0]},  # a social-force bot beside them
        ],
        "time_limit": time_limit,
    }


def _expected(times, positions, frames):
    t = np.arange(frames) * DT
    xy = np.asarray(positions)
    return np.column_stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])])


def test_tracked_people_follow_their_recordings_exactly():
    data = _env()
    spec = parse_env(data)
    (ep,) = rollout([spec], make_controller("follow"))
    frames = len(ep.drone_pos)
    assert frames == 91  # the companion's recording ends at 3 s: home, a success
    assert ep.outcome.name == "REACHED"
    c, b = data["companion"]["track"], data["bots"][0]["track"]
    np.testing.assert_allclose(ep.people_pos[:, 0], _expected(c["times"], c["positions"], frames),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(ep.people_pos[:, 1], _expected(b["times"], b["positions"], frames),
                               atol=1e-12)  # fmt: skip
    # velocity: the finite difference of the track; standing after it ends (the bot at 2.5 s)
    np.testing.assert_allclose(ep.people_vel[1:, 0], np.diff(ep.people_pos[:, 0], axis=0) / DT,
                               atol=1e-9)  # fmt: skip
    assert not ep.people_vel[-1, 1].any() and ep.people_vel[-1, 0].any()
    # the untracked bot still walks by social force (it moves and is not on a track)
    assert np.linalg.norm(ep.people_pos[-1, 2] - ep.people_pos[0, 2]) > 1.0


def test_tracked_people_are_batch_independent_and_round_trip():
    spec = parse_env(_env())
    assert parse_env(yaml.safe_load(dump_env(spec))) == spec
    other = parse_env({**_env(), "companion": {"position": [0.0, 0.0], "goals": [[3.0, 0.0]]},
                       "bots": []})  # fmt: skip
    (alone,) = rollout([spec], make_controller("follow"))
    together = rollout([other, spec], make_controller("follow"))
    assert_same_episode(together[1], alone)


def test_a_tracked_person_is_touched_like_any_other():
    spec = parse_env({**_env(bot_through_drone=True), "end_on_contact": True})
    (ep,) = rollout([spec], make_controller("straight"))
    assert ep.contact.any() and ep.contact[-1] & Contact.PERSON


def test_fused_and_staged_steps_agree_on_tracked_people():
    spec = parse_env(_env())
    ardrone = ARDroneFlight()
    fused, staged = from_specs([spec]), from_specs([spec], flight=ardrone)
    for _ in range(20):
        fused = step(fused, np.zeros((1, 3)))
        staged = step(staged, np.zeros((1, 3)), flight=ardrone)
    np.testing.assert_array_equal(fused.people_pos, staged.people_pos)
    np.testing.assert_array_equal(fused.people_vel, staged.people_vel)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"times": [0.0, 1.0, 1.0]}, "times[2]: 1.0 s is not after times[1] = 1.0 s"),
        ({"times": [0.5, 1.0, 2.0]}, "times[0]: 0.5 s, a track starts at 0 s"),
        ({"times": [0.0, 1.0]}, "positions: 3 positions for 2 times"),
        ({"positions": [[9.0, 9.0], [4.0, 0.0], [4.0, -3.0]]}, "is not the start (4.0, 3.0)"),
    ],
)
def test_bad_tracks_are_refused_in_one_line(tmp_path, change, message):
    data = _env()
    data["bots"][0]["track"] = {**data["bots"][0]["track"], **change}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(EnvFileError) as err:
        load_env(path)
    line = str(err.value)
    assert "\n" not in line and str(path) in line and message in line
    assert "bots[0].track" in line or "bots[0]: track" in line
