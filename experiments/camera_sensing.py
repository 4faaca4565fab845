"""Where the companion is seen from, on drifting on-board odometry: a world-frame tracker (the
thesis's setup, ``ardrone+onboard``) or the drone itself (``--sensing onboard+camera``).

    python experiments/camera_sensing.py RUN_FOLDER [--stages KL Lab] [--test 8] [--seed 7]
        [--rows mlp3-dagger-robust mlp3-dagger-robust+filter expert]

``RUN_FOLDER`` is the output of ``nasfm reproduce`` (its ``models/``). Each row flies the first
``--test`` test environments of every type of each stage under ``ideal``, ``ardrone+onboard`` and
``ardrone`` with ``onboard+camera`` sensing; one line per (stage, type, row, conditions): mean
metric, episodes with contact, with a person, and the largest drift while the companion waits
(``nasfm.evaluation.robustness.flight_symptoms``). ``--seed`` must be the run's seed (its
environments). A row is a policy model name, ``+filter`` flies it over the braking filter.
"""

from __future__ import annotations

import argparse

import numpy as np

from nasfm.control.expert import ExpertController
from nasfm.evaluation.robustness import flight_symptoms
from nasfm.learn.modelset import ModelSet
from nasfm.sim.conditions import PRESETS, parse_conditions
from nasfm.sim.rollout import rollout
from nasfm.sim.state import Contact
from nasfm.stages import STAGES
from nasfm.world.generate import split_specs

CONDITIONS = {
    "ideal": PRESETS["ideal"],
    "ardrone+onboard": PRESETS["ardrone+onboard"],
    "ardrone+onboard+camera": parse_conditions("ardrone", "onboard+camera"),
}


def _controller(run: str, stage: str, row: str):
    if row == "expert":
        return ExpertController
    name, _, filtered = row.partition("+")
    models = ModelSet.load(f"{run}/models", f"policy-{stage}-{name}")
    return lambda: models.controller(safety=bool(filtered))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--stages", nargs="+", default=["KL", "Lab"])
    ap.add_argument("--test", type=int, default=8)
    ap.add_argument("--seed", type=int, default=7)
    rows = ["mlp3-dagger-robust", "mlp3-dagger-robust+filter", "expert"]
    ap.add_argument("--rows", nargs="+", default=rows)
    args = ap.parse_args()
    for stage in args.stages:
        types = STAGES[stage].eval_types
        specs = split_specs(types, "test", args.seed, args.test)
        for row in args.rows:
            make = _controller(args.run, stage, row)
            for label, cond in CONDITIONS.items():
                eps = rollout(specs, make, conditions=cond)
                symptoms = flight_symptoms(eps)
                for t in types:
                    idx = [k for k, ep in enumerate(eps) if ep.env.meta.type == t]
                    drift = [symptoms[k]["wait_drift_m"] for k in idx]
                    drift = [d for d in drift if not np.isnan(d)]
                    person = sum(bool(np.any(eps[k].contact & Contact.PERSON)) for k in idx)
                    print(f"{stage} {t} {row:28s} {label:24s} "
                          f"metric {np.mean([eps[k].metric.mean() for k in idx]):.3f} "
                          f"contact {sum(eps[k].contacts > 0 for k in idx)}/{len(idx)} "
                          f"person {person} drift {max(drift) if drift else float('nan'):.2f}",
                          flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
