"""Several KL policies flown as one: their commands averaged, on fresh environments.

    python experiments/ensemble.py MODELS [--members mlp3-dagger mlp3-wide-dagger ...]
        [--alone] [--filter] [--types C M L] [--count 30] [--seed 7]

``MODELS`` is the ``models/`` folder of a full ``nasfm reproduce --seed 7``. Each member is a
KL policy of that folder (same feature layout); the ensemble row feeds all of them the same
features and flies the mean of their commands, with the folder's predictor and collision
detector as the members fly theirs. The ensemble (and with ``--alone`` every member by
itself; with ``--filter`` each of them over the braking safety filter too) flies ``--count``
fresh environments of each type (indices from ``DEV_START``): one line per (type, row).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from dev_envs import dev_specs, print_rows

from nasfm.evaluation.evaluate import evaluate
from nasfm.learn.learned import LearnedSpec
from nasfm.learn.modelset import ModelSet


class _Mean:
    """The members' commands averaged (``predict``, ``layout``, ``stem`` like one policy)."""

    def __init__(self, policies: list) -> None:
        layouts = {p.layout for p in policies}
        if len(layouts) != 1:
            raise SystemExit(f"ensemble: members of different layouts {sorted(layouts)}")
        self.policies = policies
        self.layout = policies[0].layout
        self.stem = "+".join(p.stem for p in policies)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.mean([np.asarray(p.predict(x), dtype=np.float64) for p in self.policies], 0)


def _ensemble(folder: Path, members: list[str], name: str, safety: bool):
    def build():
        sets = [ModelSet.load(folder, f"policy-KL-{m}") for m in members]
        head = dataclasses.replace(sets[0], policy=_Mean([s.policy for s in sets]))
        return head.controller(safety, name)

    return build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", type=Path)
    ap.add_argument(
        "--members", nargs="+", default=["mlp3-dagger", "mlp3-wide-dagger", "mlp3-dagger-robust"]
    )
    ap.add_argument("--types", nargs="+", default=["C", "M", "L"])
    ap.add_argument("--count", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--alone", action="store_true", help="fly every member alone too")
    ap.add_argument("--filter", action="store_true", help="and every row over the safety filter")
    args = ap.parse_args()
    specs = dev_specs(args.types, args.count, args.seed)
    rows = {}
    for safety in (False, True) if args.filter else (False,):
        suffix = " + safety filter" if safety else ""
        if args.alone:
            for m in args.members:
                name = m + suffix
                spec = LearnedSpec(str(args.models), f"policy-KL-{m}", safety=safety, name=name)
                rows[name] = spec.build
        if len(args.members) > 1:
            name = "mean of " + ", ".join(args.members) + suffix
            rows[name] = _ensemble(args.models, args.members, name, safety)
    found, _ = evaluate(specs, rows)
    print_rows(found)


if __name__ == "__main__":
    main()
