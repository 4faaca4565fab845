"""The world sensed on board (``+seen``) against the map, on the types with obstacles.

    python experiments/onboard_sensing.py [--types C K L M Lab] [--count 6] [--seed 11]
        [--time-limit 30] [--rows expert@ideal expert@ardrone+onboard ...]

Each row ``CONTROLLER@PRESET`` flies ``--count`` fresh environments of each type (the
experiments' own, ``dev_envs.dev_specs`` of ``--seed``), cut to ``--time-limit`` seconds, under
that preset of :data:`nasfm.sim.conditions.PRESETS`; one line per row: mean proxemic metric,
its ratio to the first row's (the ideal reference), episodes with any contact, with an
obstacle (walls, trunks, canopies, the floor or the bounds) and with a person, and the seconds
it took. The default rows:
the privileged expert on the map, ideal and under ``ardrone+onboard`` and
``quadrotor+mocap+gusts``; the sensed expert (``expert-sensed``) under the same with ``+seen``;
ASFM on the map and sensed under ``ardrone+onboard``.
"""

from __future__ import annotations

import argparse
import time

from dev_envs import dev_specs, episode_counts

from nasfm.control import make_controller
from nasfm.sim.conditions import PRESETS
from nasfm.sim.rollout import rollout

ROWS = [
    "expert@ideal",
    "expert@ardrone+onboard",
    "expert-sensed@ardrone+onboard+seen",
    "expert@quadrotor+mocap+gusts",
    "expert-sensed@quadrotor+mocap+gusts+seen",
    "asfm@ardrone+onboard",
    "asfm@ardrone+onboard+seen",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--types", nargs="+", default=["C", "K", "L", "M", "Lab"])
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--rows", nargs="+", default=ROWS)
    args = ap.parse_args()
    specs = [s.model_copy(update={"time_limit": min(s.time_limit, args.time_limit)})
             for s in dev_specs(args.types, args.count, args.seed)]  # fmt: skip
    reference = None
    for row in args.rows:
        name, _, preset = row.partition("@")
        t0 = time.perf_counter()
        eps = rollout(specs, lambda n=name: make_controller(n), conditions=PRESETS[preset])
        metric, touched, obstacle, person = episode_counts(eps)
        reference = metric if reference is None else reference
        print(f"{row:42s} metric {metric:.3f} ({metric / reference:.2f}x the first row) "
              f"contact {touched}/{len(eps)} obstacle {obstacle} person {person} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
