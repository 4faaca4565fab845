"""Random environments of every type of SPEC §3 (thesis 4.1.4–4.1.10, 5.2.1).

Each type has one generator that draws a :class:`Layout` in a *local frame*:
the companion starts at the origin and its first goal lies along +x. The
layout is then placed in the world by a random rigid motion (a yaw about a
random origin), so world orientation, obstacle placement, goals, bots and the
drone's start relative to the companion all vary (thesis 4.1.10).

Everything is drawn from ``np.random.default_rng(SeedSequence([seed, index,
TYPE_CODES[type]]))``: the same ``(type, index, seed)`` always gives the same
:class:`~nasfm.world.spec.EnvSpec`, and the environments of one set are
independent draws. A draw that breaks a placement rule (clearance, passage
width) is discarded and drawn again from the same generator, so the result is
still a function of ``(type, index, seed)`` alone.

Placement rules, checked on every layout (:func:`_check_layout`):

- every person point (companion start, goals, bot starts and goals) lies at least
  ``CLEARANCE`` from the footprint of every obstacle that reaches below head
  height (beams and canopies at or above the person height, ``PeopleParams.height``,
  are not obstacles to people: they walk under them);
- the drone starts at least ``CLEARANCE`` from every obstacle and ``PERSON_GAP``
  (horizontally) from every person unless it is above their heads;
- people start at least ``PERSON_GAP`` apart;
- where people must pass between columns, the gap between trunk surfaces is at
  least ``PASSAGE`` (not in Collision, whose field people never enter).

Units: metres, seconds, radians; world frame z up.
"""

from .api import (
    ENV_TYPE_NAMES,
    GENERATORS,
    WAIT_RANGE,
    env_name,
    generate,
    generate_many,
    split_specs,
    with_waits,
)
from .layout import CLEARANCE, COMPANION_SPEED, DEFAULT_COUNTS, PASSAGE, TYPE_CODES, Layout
from .types import LAB_SIZE

__all__ = [
    "CLEARANCE",
    "COMPANION_SPEED",
    "DEFAULT_COUNTS",
    "ENV_TYPE_NAMES",
    "GENERATORS",
    "LAB_SIZE",
    "PASSAGE",
    "TYPE_CODES",
    "WAIT_RANGE",
    "Layout",
    "env_name",
    "generate",
    "generate_many",
    "split_specs",
    "with_waits",
]
