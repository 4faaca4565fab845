"""The real-people stages of ``nasfm reproduce --people PATH`` (beyond the thesis).

1. **import**: the Stanford Drone Dataset folder at ``PATH`` into 30 Hz recordings
   (``OUT/people``; :mod:`nasfm.people.importers`; a video it refuses, e.g. for a step no
   person can make, is skipped with one line naming it);
2. **path predictor**: the study of :func:`nasfm.people.study.run_study` — predictors
   trained on real, simulated and both, scored per held-out scene; the controller's one
   chosen by the worst scene held out of training, every scene left out in turn, shrunk
   toward constant velocity (:mod:`nasfm.people.transfer`; each fold cached on its own,
   ``people-fold``), constant velocity where no learned one beats it on every scene
   (``OUT/people-study``);
3. **Table 8.6**: ``Real`` environments cut out of the recordings
   (:func:`nasfm.people.real.real_envs`; at most ``count``), flown by the baselines and
   the stage-KL policies with and without the safety filter (the set of
   :func:`~nasfm.pipeline.robustness.study_controllers`, without its sensed rows); the
   learned rows use the chosen predictor when it is constant velocity (a real-trained model
   lives outside the model folder, so otherwise they keep the folder's and the report says
   so).

Without ``PATH`` the stages are skipped with one line. Each step is cached.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ..config import FULL_RUN, QUICK_RUN
from ..evaluation.controllers import cache_key, is_learned
from ..evaluation.evaluate import evaluate, summarise
from ..learn.learned import LearnedSpec
from ..people.importers import find_sdd_files, read_sdd
from ..people.predictors import CV
from ..people.real import real_envs
from ..people.study import run_study
from ..people.tracks import PeopleFileError, load_people, save_recordings
from .robustness import study_controllers
from .runner import Runner

__all__ = ["REAL_STAGE", "real_people"]

#: the policy stage whose models fly the Real environments (people, no obstacles)
REAL_STAGE = "KL"


def _import(people: Path, folder: Path, log: Any) -> list[str]:
    """Pedestrians, as ``people import --split-jumps``: a walk whose box jumps where no person
    could is cut there (said per video); a video the importer refuses is skipped, said once."""
    recordings, kept = [], []
    for f in find_sdd_files([people]):  # one per video
        try:
            recordings.append(read_sdd(f, split_jumps=True))
        except PeopleFileError as exc:
            log(f"people: {exc}: skipped")
            continue
        if recordings[-1].info.get("cut_at_jumps"):
            log(f"people: {f}: {recordings[-1].info['cut_at_jumps']} walk(s) cut where a box "
                "jumps faster than any person runs")  # fmt: skip
        kept.append(str(f))
    save_recordings(recordings, folder)
    return sorted(kept)


def real_people(
    people: Path,
    out: Path,
    models_dir: Path,
    count: int | None,
    quick: bool,
    seed: int,
    key: dict[str, Any],
    runner: Runner,
) -> dict[str, Any]:
    """Run the three stages (module docstring); returns what the report needs."""
    cached, log = runner.cached, runner.log
    folder = out / "people"
    files, _ = cached("people-import", {"people": str(people)},
                      lambda: _import(people, folder, log))  # fmt: skip
    if not any(folder.glob("*.parquet")):  # a cache without its files: import again
        files = _import(people, folder, log)
    log(f"people: {len(files)} recordings of {people}")
    epochs = (QUICK_RUN if quick else FULL_RUN).real_epochs
    base = {"people": str(people), "epochs": epochs, "seed": seed}

    def fold(scene: str, compute: Any) -> Any:
        return cached("people-fold", {**base, "held_out": scene}, compute)[0]

    study, hit = cached(
        "people-study", {**base, "rule": "worst held-out scene"},
        lambda: run_study(folder, out / "people-study", epochs=epochs, seed=seed, log=log,
                          fold_cache=fold),
    )  # fmt: skip
    chosen = study["chosen"]["name"]
    log(f"people: predictor study ({'cached' if hit else 'run'}): chosen {chosen}")
    specs = real_envs(load_people(folder), count=count)
    # Table 8.6 flies the ideal simulator with no ratio to it: no sensed rows
    rows = study_controllers(REAL_STAGE, models_dir, quick, sensed=False)
    if chosen == CV:
        rows = {n: dataclasses.replace(s, predictor="cv") if isinstance(s, LearnedSpec) else s
                for n, s in rows.items()}  # fmt: skip
    episodes: list[dict[str, Any]] = []
    for name, spec in rows.items():
        k = {
            **key,
            "controller": name,
            "spec": cache_key(spec),
            "envs": [s.meta.name for s in specs],
        }

        def run(spec: Any = spec, name: str = name) -> list[dict[str, Any]]:
            r, _ = evaluate(specs, {name: spec.build})
            return r

        r, hit = cached("real-evaluate", k, run)
        episodes += r
        log(f"people: Real {name} ({'cached' if hit else 'flown'})")
    return {
        "people": str(people),
        "envs": [s.meta.name for s in specs],
        "predictor": study["chosen"],
        "predictor_folds": study.get("transfer"),
        "predictor_report": str(out / "people-study" / "predictors.md"),
        "summary": summarise(episodes),
        "learned_rows": [n for n in rows if is_learned(n)],
    }
