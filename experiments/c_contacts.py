"""Where a KL policy touches people in C: the drone's height and who moves into whom.

    python experiments/c_contacts.py MODELS [--policy mlp3-wide-dagger] [--count 30]

``MODELS`` is the ``models/`` folder of a full ``nasfm reproduce --seed 7``. The policy (by
itself, with the collision override, as the closed-loop rows fly it) and the expert fly
``--count`` fresh C environments (indices from 20000, past every split). For each contact
onset of the policy: the environment, the drone's height, whether a canopy is above it, the
touched person's speed toward the drone and the drone's toward the person. Then, for both
controllers: the share of frames with the drone within a person's height plus its contact
sphere (below 2.05 m) and the frames spent there within 1 m of a passer-by.
"""

from __future__ import annotations

import argparse

import numpy as np
from dev_envs import dev_specs

from nasfm.config import PeopleParams, SimParams
from nasfm.control.expert import ExpertController
from nasfm.evaluation.evaluate import evaluate
from nasfm.learn.learned import LearnedSpec

#: m, below this the drone's contact sphere reaches a person's height
LOW = PeopleParams().height + SimParams().collision_radius


def _under_canopy(env, xy: np.ndarray) -> np.ndarray:
    """(T,) whether a canopy's footprint covers each ground point."""
    if not env.canopies:
        return np.zeros(len(xy), dtype=bool)
    centres = np.array([c.center[:2] for c in env.canopies])
    radii = np.array([c.radius for c in env.canopies])
    return (np.linalg.norm(xy[:, None] - centres[None], axis=2) < radii[None]).any(axis=1)


def _onsets(episodes) -> None:
    for ep in episodes:
        hit = np.flatnonzero(ep.contact)
        if not hit.size:
            continue
        t = hit[0]
        drone, people = ep.drone_pos[t], ep.people_pos[t]
        dist = np.linalg.norm(people - drone[:2], axis=1)
        who = int(np.argmin(dist))
        u = (drone[:2] - people[who]) / max(dist[who], 1e-9)  # person -> drone
        print(
            f"{ep.env.meta.name} frame {t}: {'companion' if who == 0 else 'passer-by'}, "
            f"z {drone[2]:.2f} m, canopy above {bool(_under_canopy(ep.env, drone[None, :2])[0])}, "
            f"person toward drone {ep.people_vel[t, who] @ u:.2f} m/s, "
            f"drone toward person {-ep.drone_vel[t, :2] @ u:.2f} m/s"
        )


def _low(name: str, episodes) -> None:
    share, near = [], 0
    for ep in episodes:
        low = ep.drone_pos[:, 2] < LOW
        share.append(low.mean())
        others = ep.people_pos[:, 1:]
        if others.shape[1]:
            d = np.linalg.norm(others - ep.drone_pos[:, None, :2], axis=2).min(axis=1)
            near += int(np.count_nonzero(low & (d < 1.0)))
    print(f"{name}: below {LOW:.2f} m in {np.mean(share):.0%} of frames, "
          f"{near} frames there within 1 m of a passer-by")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models")
    ap.add_argument("--policy", default="mlp3-wide-dagger")
    ap.add_argument("--count", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    specs = dev_specs(["C"], args.count, args.seed)
    spec = LearnedSpec(args.models, policy=f"policy-KL-{args.policy}", name=args.policy)
    _, kept = evaluate(specs, {args.policy: spec.build, "expert": ExpertController},
                       keep_episodes=True)  # fmt: skip
    _onsets(kept[args.policy])
    for name, episodes in kept.items():
        _low(name, episodes)


if __name__ == "__main__":
    main()
