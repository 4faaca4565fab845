"""A disturbance observer under a controller: does cancelling the wind hold the drone still and
keep it off people in gusts?

    python experiments/disturbance_observer.py RUN_FOLDER [--rows expert KL:mlp3-dagger-robust]
        [--types hold C Lab] [--count 6] [--window 0.6] [--seed 7]
        [--conditions quadrotor+mocap quadrotor+mocap+gusts]

``RUN_FOLDER`` is the output of ``nasfm reproduce`` (its ``models/``). A row is ``expert`` or
``STAGE:POLICY`` (flown with the visited-state detector, ``collision-collision-mlp2-visited``);
each is flown as it is and with the observer below it, on ``--count`` fresh environments of
each type (indices from ``experiments/dev_envs.DEV_START``, none a validation or test one) and
on the hold test's (:func:`nasfm.evaluation.robustness.hold_specs`, type ``hold``). One line per
(conditions, type, row): mean metric, episodes with contact, with a person and, in the hold
test, the largest and the mean wait drift (after 3 s to settle).

The observer (:class:`Observer`) is the textbook one for a vehicle commanded in acceleration:
the command's effect is modelled as the rollout's command latency followed by a first-order lag
of the flight model's response time; what the measured velocity does beyond that model, low-
passed over ``--window`` seconds, is the disturbance, and its negative is added to the command.
"""

from __future__ import annotations

import argparse

import numpy as np
from dev_envs import DEV_START, dev_specs

from nasfm.config import SimParams
from nasfm.control.expert import ExpertController
from nasfm.evaluation.evaluate import evaluate, summarise
from nasfm.evaluation.robustness import HOLD_SETTLE_S, HOLD_TYPE, flight_symptoms, hold_specs
from nasfm.learn.learned import LearnedSpec
from nasfm.sim.conditions import PRESETS


class Observer:
    """Wraps a controller: its command less the estimated disturbance (module docstring)."""

    def __init__(self, inner, latency: int, window: float, cap: float = 2.5):
        self.inner, self.latency, self.window, self.cap = inner, latency, window, cap
        self.name = f"{inner.name}+observer"
        sim = SimParams()
        self.dt, self.a_max = sim.dt, sim.a_max
        self.tau = 0.0

    def plan_with(self, flight) -> None:
        self.tau = flight.response_time
        inner = getattr(self.inner, "plan_with", None)
        if inner is not None:
            inner(flight)

    def reset(self, world) -> None:
        self.inner.reset(world)
        B = world.batch_size
        self.estimate = np.zeros((B, 3))
        self.queue = np.zeros((self.latency + 1, B, 3))
        self.modelled = np.zeros((B, 3))  # the acceleration the model expects this step
        self.last_vel: np.ndarray | None = None

    def act(self, world) -> np.ndarray:
        vel = np.array(world.drone_vel, dtype=np.float64)
        if self.last_vel is not None:
            beyond = (vel - self.last_vel) / self.dt - self.modelled
            g = self.dt / self.window
            self.estimate = np.clip((1 - g) * self.estimate + g * beyond, -self.cap, self.cap)
        self.last_vel = vel
        accel = np.asarray(self.inner.act(world), dtype=np.float64)
        out = np.clip(accel - self.estimate, -self.a_max, self.a_max)
        self.queue = np.roll(self.queue, 1, axis=0)
        self.queue[0] = out
        alpha = self.dt / (self.tau + self.dt)
        self.modelled = self.modelled + alpha * (self.queue[self.latency] - self.modelled)
        self.modelled[world.done] = 0.0
        return out


def _rows(run: str, row: str):
    if row == "expert":
        return "expert", ExpertController
    stage, policy = row.split(":")
    spec = LearnedSpec(f"{run}/models", policy=f"policy-{stage}-{policy}",
                       collision="collision-collision-mlp2-visited", name=policy)  # fmt: skip
    return policy, spec.build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--rows", nargs="+", default=["expert", "KL:mlp3-dagger-robust"])
    ap.add_argument("--types", nargs="+", default=[HOLD_TYPE, "C", "Lab"])
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--window", type=float, default=0.6)
    ap.add_argument("--seed", type=int, default=7)
    default = ["quadrotor+mocap", "quadrotor+mocap+gusts"]
    ap.add_argument("--conditions", nargs="+", default=default)
    args = ap.parse_args()
    for kind in args.types:
        if kind == HOLD_TYPE:
            specs = hold_specs(range(DEV_START, DEV_START + args.count), args.seed)
        else:
            specs = dev_specs([kind], args.count, args.seed)
        for name in args.conditions:
            cond = PRESETS[name]
            lat = cond.sensing.command_latency
            ctrl = {}
            for row in args.rows:
                label, make = _rows(args.run, row)
                ctrl[label] = make
                ctrl[f"{label} + observer"] = lambda m=make, k=lat: Observer(m(), k, args.window)
            found, kept = evaluate(specs, ctrl, keep_episodes=True, conditions=cond)
            for s in summarise(found):
                line = (f"{name} {s['env_type']} {s['controller']}: metric "
                        f"{s['mean_metric']:.3f}, contact {s['episodes_with_contact']}, "
                        f"person {s['episodes_with_person']}")  # fmt: skip
                if kind == HOLD_TYPE:
                    eps = kept[s["controller"]]
                    symptoms = flight_symptoms(eps, settle_s=HOLD_SETTLE_S)
                    drift = [x["wait_drift_m"] for x in symptoms]
                    line += f", drift max {max(drift):.2f} mean {np.mean(drift):.2f}"
                print(line, flush=True)


if __name__ == "__main__":
    main()
