"""The social-navigation metrics, exact on hand-built episodes (batched together)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from nasfm.cli import app
from nasfm.config import SimParams
from nasfm.evaluation.social import SOCIAL_KEYS, social_metrics
from nasfm.sim.episode import Episode
from nasfm.sim.state import Contact, Outcome
from nasfm.world.spec import parse_env

SPEC = parse_env(
    {"drone": {"position": [0.0, 1.0, 2.0]}, "companion": {"position": [0, 0], "goals": [[9, 0]]}}
)

DT = SimParams().dt  # s, the default time step


def hovering(T=31, offset=(1.0, 0.0, 1.2), outcome=Outcome.REACHED):
    """The companion stands at the origin, the drone hovers at ``offset``."""
    drone = np.tile(np.asarray(offset, dtype=float), (T, 1))
    return Episode(
        SPEC,
        "test",
        outcome,
        drone,
        np.zeros((T, 3)),
        np.zeros((T, 3)),
        np.zeros((T, 1, 2)),
        np.zeros((T, 1, 2)),
        np.zeros(T, dtype=np.int8),
    )


def towards_bystander(T, z=1.2, contact=None):
    """The drone flies +x at 1 m/s from x = -3 toward a bystander standing at (3, 0).

    The companion stands at (0, -2); the commanded acceleration is 1 m/s² until frame 15.
    """
    t = np.arange(T) * DT
    drone = np.column_stack([-3.0 + t, np.zeros(T), np.full(T, z)])
    vel = np.tile([1.0, 0.0, 0.0], (T, 1))
    acc = np.zeros((T, 3))
    acc[:15, 0] = 1.0
    people = np.zeros((T, 2, 2))
    people[:, 0] = [0.0, -2.0]
    people[:, 1] = [3.0, 0.0]
    c = np.zeros(T, dtype=np.int8) if contact is None else contact
    return Episode(SPEC, "test", Outcome.REACHED, drone, vel, acc, people, np.zeros((T, 2, 2)), c)


def test_every_key_is_there_in_order():
    (m,) = social_metrics([hovering()])
    assert tuple(m) == SOCIAL_KEYS


def test_hovering_beside_the_companion():
    (m,) = social_metrics([hovering()])
    assert m["success"] == 1
    assert m["min_companion_m"] == m["mean_companion_m"] == 1.0
    assert (m["frac_intimate"], m["frac_personal"], m["frac_social"]) == (0.0, 1.0, 0.0)
    assert m["path_length_m"] == 0.0 and m["mean_jerk_m_s3"] == 0.0
    assert m["min_ttc_s"] == 10.0  # never closing: the horizon
    assert math.isnan(m["min_bystander_m"]) and math.isnan(m["bystander_frac_personal"])
    assert all(m[f"contacts_{k}"] == 0 for k in ("person", "obstacle", "floor", "bounds"))


@pytest.mark.parametrize(
    ("offset", "zone"),
    [((0.3, 0, 1.2), "frac_intimate"), ((0, 2.0, 1.2), "frac_social"), ((4.0, 0, 1.2), None)],
)
def test_zones(offset, zone):
    (m,) = social_metrics([hovering(offset=offset)])
    for key in ("frac_intimate", "frac_personal", "frac_social"):
        assert m[key] == (1.0 if key == zone else 0.0)
    assert m["success"] == (0 if zone is None else 1)  # ended outside the social zone


def test_flight_toward_a_bystander_batched_with_others():
    contact = np.zeros(61, dtype=np.int8)
    contact[10:13] = Contact.PERSON
    contact[20] = Contact.OBSTACLE | Contact.FLOOR
    eps = [
        hovering(),
        towards_bystander(31),
        towards_bystander(61, contact=contact),
        towards_bystander(31, z=3.0),
        hovering(outcome=Outcome.TIMEOUT),
    ]
    short, one_s, two_s, high, late = social_metrics(eps)
    assert short["success"] == 1 and late["success"] == 0
    # 1 s of flight: x from -3 to -2, bystander centre at x = 3 (same height)
    assert one_s["path_length_m"] == pytest.approx(1.0, abs=1e-12)
    assert one_s["min_bystander_m"] == pytest.approx(5.0, abs=1e-12)
    assert one_s["mean_bystander_m"] == pytest.approx(5.5, abs=1e-12)
    assert one_s["min_ttc_s"] == pytest.approx(5.0 - 0.55, abs=1e-12)  # gap minus both radii
    assert one_s["mean_jerk_m_s3"] == pytest.approx(30.0 / 29.0)  # one 1 m/s² step in 29 diffs
    assert one_s["success"] == 1
    assert two_s["min_bystander_m"] == pytest.approx(4.0, abs=1e-12)
    assert two_s["min_ttc_s"] == pytest.approx(4.0 - 0.55, abs=1e-12)
    assert two_s["mean_jerk_m_s3"] == pytest.approx(30.0 / 59.0)
    assert (
        two_s["contacts_person"],
        two_s["contacts_obstacle"],
        two_s["contacts_floor"],
        two_s["contacts_bounds"],
    ) == (1, 1, 1, 0)
    assert two_s["success"] == 0
    assert high["min_ttc_s"] == 10.0  # above the people's heads: no collision course
    # the companion at (0, -2, 1.2): 2 m below the drone's track at x = 0, further elsewhere
    assert one_s["min_companion_m"] == pytest.approx(math.hypot(2.0, 2.0), abs=1e-12)


def test_already_touching_is_zero_time_to_collision():
    ep = towards_bystander(31)
    people = ep.people_pos.copy()
    people[:, 1] = ep.drone_pos[:, :2] + [0.5, 0.0]
    close = Episode(
        SPEC,
        "test",
        Outcome.REACHED,
        ep.drone_pos,
        ep.drone_vel,
        ep.drone_acc,
        people,
        np.zeros_like(people),
        ep.contact,
    )
    (m,) = social_metrics([close])
    assert m["min_ttc_s"] == 0.0
    assert m["min_bystander_m"] == pytest.approx(0.5) and m["bystander_frac_personal"] == 1.0


def test_no_episodes():
    assert social_metrics([]) == []


def test_evaluate_command_shows_the_social_metrics():
    args = ["evaluate", "--stage", "AB", "--count", "1", "--baselines", "follow", "--no-ablations"]
    result = CliRunner().invoke(app, [*args, "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert {r["env_type"] for r in rows} == {"A", "B"}
    for r in rows:
        assert r["success_rate"] in (0.0, 1.0)  # one episode per type
        assert 0.0 <= r["frac_intimate"] + r["frac_personal"] + r["frac_social"] <= 1.0
        assert r["path_length_m"] > 0.0 and 0.0 <= r["min_ttc_s"] <= 10.0
    shown = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert shown.exit_code == 0 and "social-navigation metrics" in shown.stdout
