"""DAgger: the learned policy flies, the automatic expert labels the states it visits.

Behaviour cloning trains on the states the expert visits; the learned policy
then drifts into states it never saw and its errors compound (Ross, Gordon &
Bagnell 2011). The automatic expert of this project can label any state, so
each DAgger iteration:

1. flies the current policy (mixed with the expert: ``beta`` of the command is
   the expert's) on the *train* environments of the stage, with the learned path
   predictor and without the collision override;
2. records, at every frame, the policy's input features and the expert's command
   in that state;
3. trains the policy again on the demonstrations plus every labelled state so far
   (train split only; validation and test stay the expert's demonstrations).

With ``sensed`` the learner sees the world the drone senses on board (the iterations'
conditions' ``+seen``: the range sensor's memory, the camera's tracks, at the drone's own
estimate) while the expert labels from the truth, the privileged teacher of "learning by
cheating" (Chen et al. 2019): the rollout shows the labeller the truth and the learner's view
is computed from it (:class:`~nasfm.control.sensed.SensedView`).

With ``noise`` > 0 the command flown also carries Gaussian noise of that standard deviation
(m/s², per axis) while the labels stay the expert's clean commands: noise injection into the
supervisor's rollouts (DART, Laskey et al. 2017). With ``beta = 1`` that is DART alone: the
expert flies, perturbed, and the demonstrations show how it recovers from the states the
perturbations lead to.

This goes beyond the thesis, whose expert was a person with a game pad.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..control.expert import ExpertController
from ..control.nasfm import NASFMController
from ..control.sensed import SensedView, truth_flown
from ..perception.features import feature_vector
from ..sim.conditions import IDEAL, Conditions
from ..sim.flight import FlightModel
from ..sim.randomise import can_randomise, randomised
from ..sim.rollout import rollout
from ..sim.state import WorldBatch
from ..world.spec import EnvSpec
from .datasets import Dataset, Source, Standardisation
from .fastmlp import FastModel

__all__ = ["DAggerLabeller", "aggregate", "dagger"]


class DAggerLabeller:
    """Flies ``beta * expert + (1 - beta) * learner (+ noise)`` and records (features, expert
    command).

    Args:
        learner: the learned controller (its policy's features are recorded).
        expert: the labelling expert.
        beta: the expert's share of the command flown.
        noise: standard deviation of the Gaussian noise added to the command flown, m/s² per
            axis (0: none); drawn from ``seed``, so a labeller flies the same twice.
        seed: the noise's seed.
        groups: the batch as consecutive groups of environments, each with its own noise
            stream: (seed, size) per group, sizes summing to the batch (None: one group of
            ``seed``). A group draws what it would draw flown alone in a batch of its size, so
            one batch of all groups flies each environment as the groups one by one would.
        view: the learner's view of the world it is shown (None: that world, as the expert's;
            a :class:`~nasfm.control.sensed.SensedView`: the world as the drone senses it).
    """

    name = "dagger"

    def __init__(
        self,
        learner: NASFMController,
        expert: ExpertController,
        beta: float,
        noise: float = 0.0,
        seed: int | Sequence[int] = 0,
        groups: Sequence[tuple[int | Sequence[int], int]] | None = None,
        view: SensedView | None = None,
    ) -> None:
        if not noise >= 0.0:
            raise ValueError(f"noise: {noise!r} m/s² is not a standard deviation >= 0")
        self.learner = learner
        self.expert = expert
        self.beta = beta
        self.noise = float(noise)
        self.seed = seed
        self.groups = None if groups is None else [(g, int(n)) for g, n in groups]
        self.view = view
        self._rngs = self._streams()
        self.X: list[np.ndarray] = []
        self.Y: list[np.ndarray] = []
        self.env: list[np.ndarray] = []
        self.kicks: list[np.ndarray] = []  # the noise added per frame (running entries)

    def plan_with(self, flight: FlightModel) -> None:
        """The expert plans through the flight model flown (see the rollout's ``Controller``)."""
        self.expert.plan_with(flight)

    def _streams(self) -> list[tuple[np.random.Generator, int | None]]:
        """One noise generator per group, fresh (with its size; None: the whole batch)."""
        if self.groups is None:
            return [(np.random.default_rng(self.seed), None)]
        return [(np.random.default_rng(g), n) for g, n in self.groups]

    def _kick(self, shape: tuple[int, int]) -> np.ndarray:
        """This frame's noise (B, 3), each group's rows from its own stream."""
        if self.groups is None:
            return self._rngs[0][0].normal(0.0, self.noise, size=shape)
        if sum(n for _, n in self.groups) != shape[0]:
            raise ValueError(f"groups: sizes {[n for _, n in self.groups]} do not sum to the "
                             f"batch of {shape[0]}")  # fmt: skip
        return np.concatenate([rng.normal(0.0, self.noise, size=(n, shape[1]))
                               for rng, n in self._rngs])  # fmt: skip

    def reset(self, world: WorldBatch) -> None:
        self.learner.reset(world)
        self.expert.reset(world)
        if self.view is not None:
            self.view.reset(world)
        self._rngs = self._streams()

    def _own(self, world: WorldBatch, x: np.ndarray) -> np.ndarray:
        """The learner's command from the features ``x`` of this frame (computed once)."""
        learner = self.learner
        if learner.detector is not None:  # its override needs the obstacle force: its own act
            return learner.act(world)  # its predictor ignores a second call in the same frame
        return np.clip(np.asarray(learner.policy.predict(x), dtype=np.float64),
                       -learner.sim.a_max, learner.sim.a_max)  # fmt: skip

    def act(self, world: WorldBatch) -> np.ndarray:
        label = self.expert.act(world)
        seen = world if self.view is None else self.view(world)  # the learner's world
        predicted = self.learner.predictor.predict(seen)
        x = feature_vector(seen, predicted, self.learner.policy.layout, self.learner.features)
        own = self._own(seen, x)
        running = ~world.done
        self.X.append(x[running])
        self.Y.append(label[running])
        self.env.append(np.flatnonzero(running))
        command = self.beta * label + (1.0 - self.beta) * own
        if self.noise > 0.0:
            kick = self._kick(command.shape)
            self.kicks.append(kick[running])
            command = command + kick
        return command


def _labelled(
    labellers: list[DAggerLabeller], episodes: list, sizes: list[int], i: int
) -> tuple[np.ndarray, np.ndarray, list[Source]]:
    """The states and labels of iteration ``i``, one source per episode (in batch order);
    labeller ``k`` flew the next ``sizes[k]`` episodes."""
    xs, ys, sources = [], [], []
    first = 0
    for lab, size in zip(labellers, sizes, strict=True):
        x = np.concatenate(lab.X)
        y = np.concatenate(lab.Y)
        env = np.concatenate(lab.env)
        for j, ep in enumerate(episodes[first : first + size]):
            sel = env == j
            meta = ep.env.meta
            sources.append(Source(f"dagger{i}-{meta.name}", "", meta.type, int(meta.index),
                                  "train", ep.frames, int(sel.sum())))  # fmt: skip
            xs.append(x[sel])
            ys.append(y[sel])
        first += size
    return np.concatenate(xs), np.concatenate(ys), sources


def _share(beta: Callable[[int], float] | Sequence[float], i: int) -> float:
    """The expert's share of iteration ``i``, checked."""
    b = float(beta(i) if callable(beta) else (beta[i - 1] if i <= len(beta) else 0.0))
    if not 0.0 <= b <= 1.0:
        raise ValueError(f"dagger: beta {b!r} of iteration {i} is not a share in [0, 1]")
    return b


def aggregate(base: Dataset, X: np.ndarray, Y: np.ndarray, sources: Sequence[Source]) -> Dataset:
    """``base`` plus labelled states as extra *train* samples; standardisation refitted on train."""
    per = np.array([s.samples for s in sources], dtype=np.int64)
    source = np.repeat(np.arange(len(sources), dtype=np.int32) + len(base.sources), per)
    X_all = np.concatenate([base.X, X])
    Y_all = np.concatenate([base.Y, Y])
    split = np.concatenate([base.split, np.zeros(X.shape[0], dtype=np.int8)])
    train = split == 0
    return replace(
        base,
        X=X_all,
        Y=Y_all,
        split=split,
        source=np.concatenate([base.source, source]),
        standardisation=Standardisation.fit(X_all[train], Y_all[train]),
        sources=base.sources + tuple(sources),
        info={**base.info, "dagger_samples": int(base.info.get("dagger_samples", 0)) + len(X)},
    )


def _fly(flown: list, make: Callable[[list[tuple[int, int]]], DAggerLabeller], batch: int,
         cond: Conditions, draw_seed: tuple[int, int] | None, together: bool
         ) -> tuple[list, list[str], list[DAggerLabeller], list[int]]:  # fmt: skip
    """One iteration's episodes. Every ``batch`` environments ``k`` (0, 1, ...) share a noise
    stream (``make``'s groups: (k, size) each); with ``draw_seed`` = (seed, i) each batch
    flies its own draw of ``cond`` (seed, i, first environment) and so its own rollout; else
    all batches fly ``together`` in one rollout (one labeller of all the groups: the same
    episodes as one rollout per batch, padding and masking exact, in fewer, larger steps).
    Returns the episodes, the label of what each rollout flew, its labeller and its size."""
    starts = list(range(0, len(flown), batch))
    groups = [(k, len(flown[s : s + batch])) for k, s in enumerate(starts)]
    if draw_seed is None and together:
        labeller = make(groups)
        episodes = rollout(flown, labeller, batch_size=max(len(flown), 1), conditions=cond)
        return episodes, [cond.label], [labeller], [len(flown)]
    episodes, draws, labellers = [], [], []
    for group, first in zip(groups, starts, strict=True):
        drawn = cond
        if draw_seed is not None:
            drawn = randomised(cond, np.random.default_rng((*draw_seed, first)))
        draws.append(drawn.label)
        labellers.append(make([group]))
        chunk = flown[first : first + batch]
        episodes += rollout(chunk, labellers[-1], batch_size=batch, conditions=drawn)
    return episodes, draws, labellers, [n for _, n in groups]


def _record(i: int, beta: float, noise: float, labelled: int, episodes: list, cond: Conditions,
            draws: list[str] | None) -> dict[str, Any]:  # fmt: skip
    """What iteration ``i`` did, for the model's metadata and the report."""
    return {"iteration": i, "beta": beta, "noise": noise, "labelled": int(labelled),
            "contacts": int(sum(ep.contacts for ep in episodes)),
            "mean_metric": float(np.mean([ep.metric.mean() for ep in episodes])),
            "conditions": cond.label + (", randomised" if draws is not None else ""),
            **({"draws": draws} if draws is not None else {})}  # fmt: skip


def dagger(
    base: Dataset,
    specs: Sequence[EnvSpec] | Callable[[int], Sequence[EnvSpec]],
    train: Callable[[Dataset, Any], Any],
    predictor: Any,
    iterations: int = 2,
    beta: Callable[[int], float] | Sequence[float] = (0.5,),
    log: Callable[[str], None] = print,
    noise: float = 0.0,
    seed: int = 0,
    conditions: Conditions | Sequence[Conditions] = IDEAL,
    start: Any = None,
    randomise: bool = False,
    name: str = "dagger",
    batch: int = 64,
    together: bool = True,
    sensed: bool = False,
    expert: Callable[[], ExpertController] = ExpertController,
) -> tuple[Any, Dataset, list[dict[str, Any]]]:
    """Run DAgger from the expert's demonstrations.

    Args:
        base: the policy dataset of the expert's demonstrations.
        specs: the train environments to fly (their states get labelled), or a function of
            the iteration ``i`` (1-based) giving that iteration's environments (fresh ones
            each iteration widen the states the policy is taught).
        train: ``train(dataset, previous)`` trains a policy and returns the model (``predict``,
            ``layout``); ``previous`` is the last policy (None for the first), to start from.
        predictor: a factory of the path predictor the learner flies with (fresh per rollout).
        iterations: DAgger iterations (each: fly, label, retrain).
        beta: the expert's share of the command in iteration ``i`` (1-based): a function of
            ``i``, or the shares of the first iterations (0 after them). The default (0.5,)
            mixes once, then lets the learner fly alone, so that its own mistakes, not the
            expert's corrections of them, are what gets labelled (Ross et al.'s
            ``beta_i = [i = 1]``, one mixed round first).
        noise: the command noise flown, m/s² per axis (DART; labels stay clean).
        seed: the noise's seed (iteration ``i``, batch ``k``: ``(seed, i, k)``).
        conditions: the flight model, sensing and wind the iterations fly under; a sequence
            is cycled through, one entry per iteration (a robust variant: its policy is
            taught in the states that lag, noise, drift and gusts lead to, with the features
            it sees there and the expert's command for what it sees).
        start: the policy trained on ``base`` already (behaviour cloning), to begin from
            instead of ``train(base, None)``.
        randomise: every batch of ``batch`` environments flies its own draw of the
            iteration's conditions (:func:`~nasfm.sim.randomise.randomised`: the vehicle's
            parameters and the command latency; seeded by ``(seed, i, k)``): domain
            randomisation, so that the policy is taught on many vehicles instead of one.
        name: what the log lines call the run (``"<name> <stage> <i>: ..."``).
        batch: environments that share a noise stream (and, randomised, a vehicle draw).
        together: fly all of an iteration's batches as one rollout (not randomised; the same
            episodes and labels as one rollout per batch, ``False``, in fewer steps).
        sensed: the learner sees each iteration's conditions' sensed world, the expert
            labels from the truth (module docstring; not with ``randomise``).
        expert: a factory of the labelling expert (fresh per rollout; e.g. the sensed one,
            :class:`~nasfm.control.sensed.SensedExpertController`, to teach with labels from
            the sensed world instead).

    Returns:
        (the final policy, the aggregated dataset, one record per iteration).
    """
    every = [conditions] if isinstance(conditions, Conditions) else list(conditions)
    if randomise and not all(can_randomise(c) for c in every):
        raise ValueError("randomise: the ideal point mass has no vehicle to randomise")
    if randomise and sensed:
        raise ValueError("sensed: the learner's view cannot follow a randomised vehicle draw")
    data = base
    policy = start if start is not None else train(data, None)
    history = []
    for i in range(1, iterations + 1):
        b = _share(beta, i)
        cond = every[(i - 1) % len(every)]

        def make(groups: list[tuple[int, int]], policy: Any = policy, b: float = b,
                 i: int = i, cond: Conditions = cond) -> DAggerLabeller:  # fmt: skip
            learner = NASFMController(FastModel(policy), predictor())
            streams = [((seed, i, k), n) for k, n in groups]
            view = SensedView(cond) if sensed else None
            return DAggerLabeller(learner, expert(), b, noise, streams[0][0], streams, view)

        flown = list(specs(i) if callable(specs) else specs)
        drawn = (seed, i) if randomise else None
        shown = truth_flown(cond) if sensed else cond  # the labeller sees the truth
        episodes, draws, labellers, sizes = _fly(flown, make, batch, shown, drawn, together)
        X, Y, sources = _labelled(labellers, episodes, sizes, i)
        data = aggregate(data, X, Y, sources)
        history.append(_record(i, b, noise, len(X), episodes, cond, draws if randomise else None))
        log(f"{name} {base.stage} {i}: beta {b:.2f}, {cond.label}, {len(X)} labelled states, "
            f"metric {history[-1]['mean_metric']:.3f}, {history[-1]['contacts']} contacts "
            "while flying")  # fmt: skip
        policy = train(data, policy)
    return policy, data, history
