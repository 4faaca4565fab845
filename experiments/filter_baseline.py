"""How often the braking safety filter overrides a policy, for the policies of several runs side by
side (the same test environments, the same filter, one process).

    python experiments/filter_baseline.py RUN_FOLDER[:POLICY] ... [--policy mlp3-dagger]
        [--stages AB D KL Lab] [--seed 7]

Each ``RUN_FOLDER`` is the output of a ``nasfm reproduce`` (its ``models/``; an older version's
run too, as long as its model files load). Its ``policy-STAGE-POLICY`` (``--policy`` unless the
entry names one) flies over the filter with that folder's path predictor, with its collision
detector's override and without it, as ``nasfm reproduce`` flies its ``+ safety filter`` rows,
on every test environment of each stage's types; the expert flies the same environments over
the same filter. One line per (type, row): episodes with contact, mean metric, and the share of
frames whose command the filter raised.
"""

from __future__ import annotations

import argparse

from nasfm.control.expert import ExpertController
from nasfm.control.safety import SafetyFilter
from nasfm.evaluation.evaluate import evaluate, summarise
from nasfm.learn.modelset import ModelSet
from nasfm.stages import STAGES
from nasfm.world.generate import split_specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--policy", default="mlp3-dagger")
    ap.add_argument("--stages", nargs="+", default=["AB", "D", "KL", "Lab"])
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    for stage in args.stages:
        types = STAGES[stage].eval_types
        specs = split_specs(types, "test", args.seed)
        rows = {"expert + safety filter": lambda: SafetyFilter(ExpertController())}
        for entry in args.runs:
            run, _, policy = entry.partition(":")
            policy = policy or args.policy
            for collision, label in ((None, ""), ("off", " w/o collision override")):
                models = ModelSet.load(f"{run}/models", f"policy-{stage}-{policy}",
                                       collision=collision)  # fmt: skip
                name = f"{run}: {policy}{label} + safety filter"
                rows[name] = lambda m=models, n=name: m.controller(safety=True, name=n)
        found, _ = evaluate(specs, rows)
        for s in summarise(found):
            print(f"{s['env_type']} {s['controller']}: contact {s['episodes_with_contact']}/"
                  f"{s['episodes']}, metric {s['mean_metric']:.3f}, "
                  f"braked {100 * s['frac_braked']:.1f} %", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
