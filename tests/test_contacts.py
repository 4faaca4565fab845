"""Contact analysis (nasfm.evaluation.contacts): hand-built episodes with known answers."""

import numpy as np
import pytest

from nasfm.evaluation.contacts import contact_events, contact_summary, coverage
from nasfm.sim.episode import Episode
from nasfm.sim.state import Contact, Outcome
from nasfm.world.generate import generate


def _episode(contact, drone_pos, drone_vel, people_pos, people_vel):
    return Episode(
        env=generate("D", 0, 0),
        controller="mlp3",
        outcome=Outcome.TIMEOUT,
        drone_pos=np.asarray(drone_pos, float),
        drone_vel=np.asarray(drone_vel, float),
        drone_acc=np.zeros((len(contact), 3)),
        people_pos=np.asarray(people_pos, float),
        people_vel=np.asarray(people_vel, float),
        contact=np.asarray(contact, np.int8),
    )


def test_events_name_the_touched_person_and_the_state():
    T = 5
    # companion at the origin walking +x at 1 m/s; a bystander at (5, 0) standing
    people = np.tile([[[0.0, 0.0], [5.0, 0.0]]], (T, 1, 1))
    pvel = np.tile([[[1.0, 0.0], [0.0, 0.0]]], (T, 1, 1))
    drone = np.tile([0.0, 0.5, 1.0], (T, 1))  # beside the companion (bearing 90°), 0.5 m away
    drone[4] = [5.4, 0.0, 1.0]  # then at the bystander's side
    dvel = np.tile([0.0, -2.0, 0.0], (T, 1))  # toward the companion at 2 m/s
    dvel[4] = [-1.0, 0.0, 0.0]
    person, floor = int(Contact.PERSON), int(Contact.PERSON | Contact.FLOOR)
    ep = _episode([0, person, person, 0, floor], drone, dvel, people, pvel)
    rows = contact_events([ep])
    assert [r["frame"] for r in rows] == [1, 4]  # onsets only: frame 2 continues frame 1
    a, b = rows
    assert a["kinds"] == "person" and a["person"] == "companion"
    assert a["bearing_deg"] == pytest.approx(90.0)
    assert a["horizontal_m"] == pytest.approx(0.5)
    assert a["distance_m"] == pytest.approx(np.hypot(0.5, 0.2))  # centre point at 1.2 m
    assert a["closing_ms"] == pytest.approx(2.0)  # the drone's velocity toward the companion
    assert b["kinds"] == "person+floor" and b["person"] == "bystander"
    assert b["closing_ms"] == pytest.approx(1.0)
    s = contact_summary(rows, episodes=1)
    assert s["episodes_with"] == {"floor": 1, "person": 1}
    assert s["person_onsets"] == {"companion": 1, "bystander": 1}


def test_standing_companion_has_no_bearing():
    T = 2
    ep = _episode([0, int(Contact.OBSTACLE)], np.tile([1.0, 1.0, 2.0], (T, 1)),
                  np.zeros((T, 3)), np.zeros((T, 1, 2)), np.zeros((T, 1, 2)))  # fmt: skip
    (row,) = contact_events([ep])
    assert row["kinds"] == "obstacle" and row["person"] == ""
    assert np.isnan(row["bearing_deg"]) and np.isnan(row["closing_ms"])


def test_coverage_ratio_tells_unvisited_states():
    rng = np.random.default_rng(0)
    train = rng.normal(size=(2000, 3))
    std = np.array([1.0, 1.0, 1.0])
    inside = coverage(rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), train, std)
    assert 0.5 < inside["ratio"] < 2.0
    far = coverage(rng.normal(size=(50, 3)) + 6.0, rng.normal(size=(50, 3)), train, std)
    assert far["ratio"] > 5.0
    with pytest.raises(ValueError, match="empty"):
        coverage(train[:3], train[:3], train[:0], std)


def test_episode_rows_carry_their_onsets_and_the_report_counts_them_by_class(tmp_path):
    from nasfm.evaluation.evaluate import episode_rows, summarise
    from nasfm.report.contacts import contact_rows, contact_section

    T = 5
    people = np.tile([[[0.0, 0.0], [5.0, 0.0]]], (T, 1, 1))
    pvel = np.tile([[[1.0, 0.0], [0.0, 0.0]]], (T, 1, 1))
    drone = np.tile([0.0, 0.5, 1.0], (T, 1))
    drone[4] = [5.4, 0.0, 1.0]
    person, floor = int(Contact.PERSON), int(Contact.PERSON | Contact.FLOOR)
    touched = _episode([0, person, person, 0, floor], drone, np.zeros((T, 3)), people, pvel)
    clean = _episode([0] * T, drone, np.zeros((T, 3)), people, pvel)
    rows = [r | {"stage": "D"} for r in episode_rows([touched, clean], "mlp3")]
    assert [o["frame"] for o in rows[0]["contact_onsets"]] == [1, 4]
    assert rows[1]["contact_onsets"] == []
    (s,) = summarise(rows)
    assert s["episodes_with_person"] == 1 and s["episodes_with_floor"] == 1
    assert s["episodes_with_obstacle"] == 0
    (r,) = contact_rows(rows)
    # the floor onset was with the bystander: one class per onset
    counts = (r["episodes"], r["touched"], r["companion"], r["bystander"], r["floor"])
    assert counts == (2, 1, 1, 1, 0)
    # the median of the companion onset (beside, 90°) and the bystander one (ahead of it, 0°)
    assert r["person_bearing_deg"] == pytest.approx(45.0)
    md = "\n".join(contact_section(tmp_path, rows, {"D": {"D": "mlp3"}}))
    assert "| D | `mlp3` | 2 | 1 | 1 | 1 | 0 | 0 | 0 |" in md
    assert (tmp_path / "figures" / "contact-onsets.png").stat().st_size > 10_000
