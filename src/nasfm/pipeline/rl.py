"""The pipeline's RL stage: each stage's DAgger policy fine-tuned by PPO, cached.

For every row of the variant table fine-tuned by reinforcement learning
(:func:`~nasfm.stages.rl_variants`: ``mlp3-dagger-rl``, of ``mlp3-dagger``) and every policy
stage whose learning results hold the row's base (:attr:`~nasfm.stages.Variant.rl_of`, trained
by the DAgger stage of this run), one :class:`~.runner.Piece`: :func:`nasfm.learn.rl.fine_tune_file`
on the base's file for :attr:`ReproduceSettings.rl_steps_count` env-steps in
:attr:`ReproduceSettings.rl_envs_count` environments of the stage's own train types (in the
ideal simulator, at the run's seed; :func:`nasfm.learn.rl.training_env`), the model written to
``OUT/models/policy-<stage>-<variant>.npz`` with its learning curve beside it
(``<stem>.curve.json``). A piece is keyed by the base file's digest and PPO's settings, so a
DAgger policy trained again to the same file is not fine-tuned again. Its output (the file,
the curve, the seconds) becomes the row's entry of the stage's learning results
(:attr:`~nasfm.stages.Variant.key`), and so of ``results.json``'s ``learning``; the closed loop,
the study and the headline then fly the model file like every other policy's.
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import partial
from typing import Any

from ..learn.rl import RL_INDEX_START, PPOConfig, fine_tune_file
from ..stages import POLICY_STAGES, VARIANTS, Variant, model_filename, rl_variants
from .cache import cached_files, file_digest
from .learning import Place
from .runner import Log, Piece, Runner

__all__ = ["rl_config", "rl_jobs", "rl_stage"]


def rl_config(at: Place) -> PPOConfig:
    """PPO's settings in this run: its steps, batch and seed."""
    s = at.settings
    return PPOConfig(steps=max(1, s.rl_steps_count), num_envs=s.rl_envs_count, seed=s.seed,
                     env_seed=s.seed)  # fmt: skip


def _base_file(learned: dict[str, Any], variant: Variant) -> str | None:
    """The file of the variant ``variant`` fine-tunes, where the stage's results hold it."""
    base = VARIANTS[variant.rl_of]
    entry = learned.get(base.key, {})
    if entry.get("variant", base.name) != base.name:  # e.g. the DART policy under "dagger"
        return None
    return entry.get("file")


def rl_jobs(
    at: Place, learned: dict[tuple[str, str], dict[str, Any]]
) -> list[tuple[str, Variant, str, Any]]:
    """(stage, variant, base file, cache key) of every fine-tuning of this run (none with
    ``rl_steps`` 0)."""
    if at.settings.rl_steps_count == 0:
        return []
    config = rl_config(at).model_dump(mode="json")
    jobs = []
    for stage in POLICY_STAGES:
        results = learned.get(("policy", stage))
        for v in rl_variants().values():
            base = None if results is None or not v.of_stage(stage) else _base_file(results, v)
            if base is not None:
                key = {"stage": stage, "variant": v.name, "base": file_digest(base),
                       "ppo": config, "index_start": RL_INDEX_START}  # fmt: skip
                jobs.append((stage, v, base, key))
    return jobs


def _cache_name(stage: str, variant: Variant) -> str:
    return f"rl-{variant.name}-{stage}"


def _fine_tuned(at: Place, stage: str, variant: Variant, base: str, key: Any,
                log: Log) -> dict[str, Any]:  # fmt: skip
    """A piece of :func:`rl_stage`: one fine-tuning, trained and cached."""
    config = rl_config(at)
    path = at.models / model_filename("policy", stage, variant.name)

    def compute() -> dict[str, Any]:
        t0 = time.perf_counter()
        model, curve_file, curve = fine_tune_file(base, stage, path, config, log=log)
        if model != path:
            raise ValueError(f"{base}: its fine-tuning is named {model.name}, the row "
                             f"{variant.name} needs {path.name}")  # fmt: skip
        return {"variant": variant.name, "file": str(model), "curve_file": str(curve_file),
                "base_file": base, "curve": curve, "env_steps": curve[-1]["env_steps"],
                "seconds": time.perf_counter() - t0}  # fmt: skip

    out, hit = cached_files(at.cache, _cache_name(stage, variant), key, compute,
                            lambda o: [o["file"], o["curve_file"]])  # fmt: skip
    last = out["curve"][-1]
    log(f"{variant.name} {stage}: {last['env_steps']:,} env-steps, {out['seconds']:.0f} s "
        f"({'cached' if hit else 'trained'})")  # fmt: skip
    return out


def rl_stage(at: Place, learned: dict[tuple[str, str], dict[str, Any]], runner: Runner) -> None:
    """Every RL fine-tuning of the run (see the module), the ones not yet cached first in the
    ``runner``'s workers; each output is put into ``learned`` under its row's key."""
    jobs = rl_jobs(at, learned)
    bare = replace(at, log=print)
    pieces = [Piece(_cache_name(st, v), key, partial(_fine_tuned, bare, st, v, base, key))
              for st, v, base, key in jobs]  # fmt: skip
    for (stage, v, _, _), out in zip(jobs, runner.run(pieces), strict=True):
        learned[("policy", stage)][v.key] = out
