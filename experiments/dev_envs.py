"""What the experiments share: fresh environments (indices from :data:`DEV_START`, far past
every split's, so neither validation nor test ones) and the line each prints per flown row.

The experiments import it as a sibling module (``python experiments/NAME.py`` puts this
folder on the path).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from nasfm.evaluation.evaluate import summarise
from nasfm.sim.state import Contact
from nasfm.world.generate import generate
from nasfm.world.spec import EnvSpec

#: The first environment index flown (far above every split's).
DEV_START = 20000
#: The contact bits counted as touching the static world (an obstacle, the floor, the bounds).
OBSTACLE = Contact.OBSTACLE | Contact.FLOOR | Contact.BOUNDS


def dev_specs(types: Sequence[str], count: int, seed: int) -> list[EnvSpec]:
    """``count`` fresh environments of each type, in type order."""
    return [generate(t, DEV_START + i, seed) for t in types for i in range(count)]


def print_rows(found: Sequence[dict[str, Any]], prefix: str = "") -> None:
    """One line per (type, row) of evaluated episodes: the mean metric and the episodes with
    contact, with a person, with an obstacle."""
    for s in summarise(found):
        print(
            f"{prefix}{s['env_type']} {s['controller']}: {s['episodes']} episodes, "
            f"metric {s['mean_metric']:.3f}, contact {s['episodes_with_contact']}, "
            f"person {s['episodes_with_person']}, obstacle {s['episodes_with_obstacle']}"
        )


def episode_counts(episodes: Sequence[Any]) -> tuple[float, int, int, int]:
    """Flown episodes' mean proxemic metric and the episodes with any contact, with the static
    world (:data:`OBSTACLE`) and with a person."""
    metric = float(np.mean([ep.metric.mean() for ep in episodes]))
    touched = sum(bool(ep.contact.any()) for ep in episodes)
    obstacle = sum(bool(np.any(ep.contact & OBSTACLE)) for ep in episodes)
    person = sum(bool(np.any(ep.contact & Contact.PERSON)) for ep in episodes)
    return metric, touched, obstacle, person
