"""The batched environment's core: ``num_envs`` drones in one batch, no Gymnasium in it.

:class:`BatchedCompanionEnv` is what :class:`nasfm.gym_vector.CompanionVectorEnv` (the
Gymnasium ``VectorEnv``, whose docstring documents the observation, the reward, the ends, the
autoreset and ``info``) steps: one :func:`nasfm.sim.engine.step` over the whole batch, the
feature vectors of all environments in one :func:`~nasfm.perception.features.feature_vector`
call, the reward's terms as arrays, ended environments replaced in one
:func:`nasfm.sim.repack.put`. It lives here, below ``gym_vector``, so that the learning code
(:mod:`nasfm.learn.rl`) can train in it; it has the same ``reset`` / ``step`` and
attributes, without the spaces.

Beyond the Gymnasium adapter's defaults, for training (the defaults keep it equal to single
:class:`nasfm.gym.CompanionEnv` environments): ``index_start`` draws the generator's indices
from ``[index_start, 2³¹ − 1)`` (past every thesis set: never a validation or test
environment), ``passers_by`` and ``waits`` mark the environments generated with passers-by
crossing the companion's path (:func:`~nasfm.world.generate.generate`) and with the companion
standing at its goals (:func:`~nasfm.world.generate.with_waits`).

**Safety shaping**: the reward's terms beyond the metric, each in ``info``, are
:mod:`nasfm.learn.rl_reward`'s (0 by default, so the Gymnasium adapter's reward is the metric
minus the per-frame contact and command costs; the RL fine-tuning sets them,
:data:`nasfm.learn.rl.RL_REWARD`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import FeatureParams, SimParams
from ..perception.features import Layout, feature_vector, feature_width
from ..sim.conditions import Conditions, Disturbances
from ..sim.engine import step
from ..sim.repack import put
from ..sim.state import CONTACT_KINDS, Contact, Outcome, WorldBatch, from_specs
from ..world.generate import generate, with_waits
from ..world.metric import proxemic_score
from ..world.spec import EnvSpec
from .rl_reward import RewardParams, obstacle_closeness, person_closeness

__all__ = [
    "KIND_NAMES",
    "TERMS",
    "BatchedCompanionEnv",
    "RewardParams",
    "seeded_rng",
]

#: The kinds of contact the episode statistics count, in the tables' order.
KIND_NAMES: tuple[str, ...] = tuple(name for _, name in CONTACT_KINDS)
#: The contact bits of each kind of ``KIND_NAMES``, in its order.
_KIND_BITS = np.array([int(bit) for bit, _ in CONTACT_KINDS], dtype=np.int8)
_PERSON_KIND = KIND_NAMES.index("person")
_OBSTACLE_BITS = int(Contact.OBSTACLE | Contact.FLOOR | Contact.BOUNDS)
#: The reward's terms, each an array in ``info`` (the metric added, the others subtracted).
TERMS = ("metric", "contact_cost", "command_cost", "proximity_cost", "onset_cost")
#: Highest index a reset draws (the single environment's bound).
INDEX_BOUND = 2**31 - 1


def _spliced(state, fresh, rows: np.ndarray):
    """A batched state dataclass with its ``rows`` taken from ``fresh`` (new arrays)."""
    changes = {}
    for f in dataclasses.fields(state):
        a = getattr(state, f.name).copy()
        a[rows] = getattr(fresh, f.name)
        changes[f.name] = a
    return dataclasses.replace(state, **changes)


def seeded_rng(seed: int | None) -> np.random.Generator:
    """The generator Gymnasium's ``seeding.np_random(seed)`` gives (PCG64 of a SeedSequence)."""
    if seed is not None and not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed must be an integer ≥ 0, got {seed!r}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


def _flags(value: bool | Sequence[bool], n: int, name: str) -> np.ndarray:
    flags = np.full(n, bool(value)) if isinstance(value, bool) else np.asarray(value, bool)
    if flags.shape != (n,):
        raise ValueError(f"{name}: one flag per environment ({n}), got {flags.shape}")
    return flags


class BatchedCompanionEnv:
    """``num_envs`` drones beside their companions, stepped as one batch (see the module).

    Args:
        num_envs: environments in the batch.
        env_type: the type every environment plays, or one type per environment.
        specs: instead of ``env_type``, one environment per batch entry, played again at every
            reset (``env_index`` is then its ``meta.index``, or -1).
        seed: seed of the generator (``generate(type, index, seed)``).
        layout: the feature layout of the observation (``"full"``: 15 values).
        reward: the reward's weights.
        feature_params: the force features' settings.
        sim_params: the simulator's settings.
        same_step: autoreset in the ending step (Gymnasium's ``SAME_STEP``), else in the next.
        index_start: the least generator index a reset draws.
        passers_by: per environment (or for all), generated with passers-by.
        waits: per environment (or for all), its companion stands at its goals.
        conditions: what every environment of the batch flies under (the flight model, the
            sensing and its command latency, the wind: :class:`~nasfm.sim.conditions.Conditions`,
            e.g. a :func:`~nasfm.sim.randomise.randomised` draw); the observation is then the
            sensed world's, the reward the true one's. None: the ideal drone, exactly sensed.
            Not with ``same_step`` nor with on-board sensing (``+seen``).
    """

    def __init__(
        self,
        num_envs: int = 8,
        env_type: str | Sequence[str] = "K",
        *,
        specs: Sequence[EnvSpec] | None = None,
        seed: int = 0,
        layout: str = Layout.FULL,
        reward: RewardParams | None = None,
        feature_params: FeatureParams | None = None,
        sim_params: SimParams | None = None,
        same_step: bool = False,
        index_start: int = 0,
        passers_by: bool | Sequence[bool] = False,
        waits: bool | Sequence[bool] = False,
        conditions: Conditions | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"CompanionVectorEnv: num_envs must be ≥ 1, got {num_envs}")
        types = [env_type] * num_envs if isinstance(env_type, str) else list(env_type)
        if specs is not None:
            types = [s.env_type for s in specs]
        if len(types) != num_envs:
            raise ValueError(f"CompanionVectorEnv: {len(types)} environments for {num_envs}")
        if not 0 <= index_start < INDEX_BOUND:
            raise ValueError(f"index_start must be in [0, {INDEX_BOUND}), got {index_start}")
        self.specs = None if specs is None else tuple(specs)
        self.num_envs = num_envs
        self.env_types = tuple(types)
        self.gen_seed = int(seed)
        self.same_step = bool(same_step)
        self.index_start = int(index_start)
        self.passers_by = _flags(passers_by, num_envs, "passers_by")
        self.waits = _flags(waits, num_envs, "waits")
        if conditions is not None and (same_step or conditions.sensing.on_board):
            raise ValueError("CompanionVectorEnv: conditions only with NEXT_STEP, not +seen")
        self.conditions = None if conditions is None or conditions.is_ideal else conditions
        self._flight = None if self.conditions is None else self.conditions.flight_model()
        self._senses: Disturbances | None = None
        self.layout = Layout(layout)
        self.obs_width = feature_width(self.layout)
        self.reward_params = reward or RewardParams()
        self.feature_params = feature_params or FeatureParams()
        self.sim_params = sim_params or SimParams()
        self._rngs: list[np.random.Generator] | None = None
        self._world: WorldBatch | None = None
        self.env_index = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._command = np.zeros((num_envs, 3))
        self._contact = np.zeros(num_envs, dtype=np.int8)
        self._ep_metric = np.zeros(num_envs)
        self._ep_frames = np.zeros(num_envs, dtype=np.int64)
        self._ep_return = np.zeros(num_envs)
        self._ep_contacts = np.zeros((num_envs, len(KIND_NAMES)), dtype=np.int64)

    @property
    def world(self) -> WorldBatch:
        """The current batch (read-only)."""
        if self._world is None:
            raise RuntimeError("CompanionVectorEnv: call reset() first")
        return self._world

    # ------------------------------------------------------------------------- resets

    def _seed(self, seed: int | Sequence[int] | None) -> None:
        if seed is None and self._rngs is not None:
            return
        if seed is None or isinstance(seed, int | np.integer):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} environments")
        self._rngs = [seeded_rng(s) for s in seeds]

    def _generate(self, i: int, index: int) -> EnvSpec:
        try:
            spec = generate(self.env_types[i], index, self.gen_seed, passers_by=self.passers_by[i])
        except ValueError:  # passers-by a layout cannot hold (the Lab's room: outside its bounds)
            if not self.passers_by[i]:
                raise
            spec = generate(self.env_types[i], index, self.gen_seed)
        c = spec.companion
        if self.waits[i] and c.wait is None and c.track is None:
            spec = with_waits(spec)
        return spec

    def _fresh(self, rows: np.ndarray) -> WorldBatch:
        """The next environment of each of ``rows``, packed into one batch."""
        assert self._rngs is not None
        specs = []
        for i in rows.tolist():  # one generator per environment: a loop over the resets only
            if self.specs is not None:
                specs.append(self.specs[i])
                index = self.specs[i].meta.index
                self.env_index[i] = -1 if index is None else index
                continue
            index = int(self._rngs[i].integers(self.index_start, INDEX_BOUND))
            self.env_index[i] = index
            specs.append(self._generate(i, index))
        return from_specs(specs, params=self.sim_params, flight=self._flight)

    def _restart(self, rows: np.ndarray) -> np.ndarray:
        """Start new episodes in ``rows``; returns their first observations (k, n)."""
        fresh = self._fresh(rows)
        if self._world is None or rows.size == self.num_envs:
            self._world = fresh
        else:
            self._world = put(self._world, rows, fresh)
        self._command[rows] = 0.0
        self._contact[rows] = fresh.contact
        self._ep_metric[rows] = self._metric(fresh)
        self._ep_frames[rows] = 1
        self._ep_return[rows] = 0.0
        self._ep_contacts[rows] = 0
        self._autoreset[rows] = False
        if self.conditions is None:
            return self._observe(fresh)
        senses = Disturbances(self.conditions, fresh)
        if self._senses is None or rows.size == self.num_envs:
            self._senses = senses
        else:  # the sensor's and the gusts' state of the new episodes spliced in
            for name in ("_sensor", "_gusts"):
                setattr(self._senses, name, _spliced(getattr(self._senses, name),
                                                     getattr(senses, name), rows))  # fmt: skip
        return np.zeros((rows.size, self.obs_width), np.float32)  # observed once all are in

    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every environment (or in ``options["reset_mask"]``'s)."""
        self._seed(seed)
        mask = (options or {}).get("reset_mask")
        if mask is None or self._world is None:
            rows = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must have shape ({self.num_envs},), {mask.shape}")
            rows = np.flatnonzero(mask)
        fresh_obs = self._restart(rows) if rows.size else None  # a part of a batch: maybe none
        if self._senses is not None:
            obs = self._observe(self._senses.seen(self.world))
        else:
            obs = fresh_obs if rows.size == self.num_envs else self._observe(self.world)
        reset = np.zeros(self.num_envs, dtype=bool)
        reset[rows] = True
        return obs, self._info({k: np.zeros(self.num_envs) for k in TERMS}, reset)

    # ------------------------------------------------------------------------- the step

    def _metric(self, world: WorldBatch) -> np.ndarray:
        xy = world.companion_pos
        centre = np.concatenate([xy, np.full((xy.shape[0], 1), self.feature_params.centre_height)],
                                axis=1)  # fmt: skip
        return proxemic_score(centre, world.drone_pos)

    def _observe(self, world: WorldBatch) -> np.ndarray:
        predicted = world.companion_pos + world.companion_vel * self.feature_params.horizon
        return feature_vector(world, predicted, self.layout, self.feature_params).astype(np.float32)

    def _info(self, terms: dict[str, np.ndarray], autoreset) -> dict[str, Any]:
        w = self.world
        return {
            **terms,
            "contact": w.contact.copy(),
            "outcome": w.outcome.copy(),
            "time": w.time,
            "env_index": self.env_index.copy(),
            "autoreset": autoreset,
        }

    def _terms(self, command: np.ndarray, onset: np.ndarray) -> dict[str, np.ndarray]:
        """The reward's terms of the new frame (see the module and ``gym_vector``)."""
        r, w = self.reward_params, self.world
        bits = w.contact.astype(np.int64)
        contact_cost = (r.person_cost * ((bits & int(Contact.PERSON)) != 0)
                        + r.obstacle_cost * ((bits & _OBSTACLE_BITS) != 0))  # fmt: skip
        change = np.sum((command - self._command) ** 2, axis=1) / self.sim_params.a_max**2
        proximity = np.zeros(self.num_envs)
        if r.proximity_cost > 0:
            proximity += r.proximity_cost * person_closeness(w, self.sim_params, r)
        if r.obstacle_proximity_cost > 0:
            proximity += r.obstacle_proximity_cost * obstacle_closeness(w, self.sim_params, r)
        person = onset[:, _PERSON_KIND]
        onset_cost = (r.person_onset_cost * person
                      + r.obstacle_onset_cost * (onset.sum(axis=1) - person))  # fmt: skip
        return {
            "metric": self._metric(w),
            "contact_cost": contact_cost,
            "command_cost": r.command_weight * change,
            "proximity_cost": proximity,
            "onset_cost": onset_cost,
        }

    def _episode_stats(
        self, done: np.ndarray, reward: np.ndarray, onset: np.ndarray, person_end: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Book the step, then the ended episodes' figures (zero where ``done`` is False)."""
        self._ep_contacts += onset
        self._contact = self.world.contact.copy()
        self._ep_return += reward
        outcome = np.where(person_end, np.int8(Outcome.COLLISION), self.world.outcome)
        stats: dict[str, np.ndarray] = {
            "metric": np.where(done, self._ep_metric / np.maximum(self._ep_frames, 1), 0.0),
            "outcome": np.where(done, outcome, 0).astype(np.int8),
            "length": np.where(done, self._ep_frames - 1, 0),
            "return": np.where(done, self._ep_return, 0.0),
        }
        for k, name in enumerate(KIND_NAMES):
            stats[f"contacts_{name}"] = np.where(done, self._ep_contacts[:, k], 0)
        return stats

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Fly one frame in every environment with ``actions`` (num_envs, 3) m/s²."""
        a = self.sim_params.a_max
        command = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 3)
        rows = np.flatnonzero(self._autoreset)  # NEXT_STEP: these start again, unflown
        if rows.size:
            command = command.copy()
            command[rows] = 0.0
        if self._senses is None:
            self._world = step(self.world, command, self.sim_params)
        else:  # the command as the drone receives it (late), the wind over the step
            wind = self._senses.air(self.world)
            flown = self._senses.command(command)
            self._world = step(self.world, flown, self.sim_params, self._flight, wind)
        command = np.clip(command, -a, a)
        stepped = ~self._autoreset
        bits = self._world.contact
        onset = ((bits[:, None] & _KIND_BITS) & ~(self._contact[:, None] & _KIND_BITS)) != 0
        onset &= stepped[:, None]
        terms = self._terms(command, onset)
        for term in terms.values():
            term[rows] = 0.0
        reward = terms["metric"] - sum(v for k, v in terms.items() if k != "metric")
        self._command = command
        self._ep_metric += np.where(stepped, terms["metric"], 0.0)
        self._ep_frames += stepped
        outcome = self._world.outcome
        person_end = stepped & (outcome == Outcome.RUNNING) & self.reward_params.end_on_person
        person_end &= (bits & int(Contact.PERSON)) != 0
        ended = (outcome == Outcome.REACHED) | (outcome == Outcome.COLLISION) | person_end
        terminated = stepped & ended
        truncated = stepped & (outcome == Outcome.TIMEOUT)
        done = terminated | truncated
        stats = self._episode_stats(done, reward, onset, person_end)
        obs = self._observe(self._world) if self._senses is None else None
        reset = np.zeros(self.num_envs, dtype=bool)
        info: dict[str, Any] = {}
        if self.same_step and done.any():
            ended = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in ended.tolist():  # Gymnasium's layout: one array per ended environment
                final_obs[i] = obs[i].copy()
            info["final_info"] = self._info(terms, reset.copy())
            info["final_info"]["episode_stats"] = stats
            info.update(final_obs=final_obs, _final_obs=done, _final_info=done)
            rows = ended
        if rows.size:
            fresh_obs = self._restart(rows)
            if obs is not None:
                obs[rows] = fresh_obs
            reset[rows] = True
        if self._senses is not None:
            obs = self._observe(self._senses.seen(self._world))
        self._autoreset = np.zeros(self.num_envs, dtype=bool) if self.same_step else done
        info.update(self._info(terms, reset))
        info.update(episode_stats=stats, _episode_stats=done)
        return obs, reward, terminated, truncated, info
