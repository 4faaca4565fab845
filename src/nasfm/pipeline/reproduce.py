"""``nasfm reproduce``: the whole thesis from one command, stage by stage, cached.

Stages (each caches its outputs under ``OUT/``, keyed by its inputs and settings,
so a second run reuses them and an interrupted run resumes where it stopped):

1. ``demos``     record the demonstration sets (expert; Paths: companion only;
                 Collision: straight flights) — episode files resume one by one;
2. ``predictor`` path dataset -> human path predictors (Table 5.1);
3. ``collision`` collision dataset -> collision detectors (Table 5.2);
4. ``policies``  per stage AB, D, KL, Lab: dataset (goal feature from the learned
                 predictor) -> naive, linear, 3- and 5-layer policies (Tables 6.1-6.4);
5. ``evaluate``  every policy in closed loop with predictor and collision override,
                 the expert, ASFM and follow-me, plus variants of the best policy, on
                 each stage's test environments (Tables 8.1-8.4); the learned rows also
                 on the validation environments, where our best variant per type is
                 chosen; showcase episodes for the figures (:mod:`.closed_loop`);
6. ``report``    ``OUT/results.json``, then ``OUT/REPORT.md`` and ``OUT/index.html``
                 written from it (:func:`nasfm.report.reproduce.write_report`).

Models are kept under ``OUT/models/`` with the names ``<kind>-<stage>-<model>``.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..io_utils import atomic_write_text
from ..stages import POLICY_STAGES, STAGES

__all__ = ["ReproduceSettings", "cached_json", "reproduce"]

#: Policy stages and the environment types their demonstrations come from.
STAGE_TYPES: dict[str, tuple[str, ...]] = {n: STAGES[n].train_types for n in POLICY_STAGES}
PARTS = ("train", "val", "test")


@dataclass(frozen=True)
class ReproduceSettings:
    """What ``nasfm reproduce`` runs.

    Attributes:
        out: the report folder (also holds the cache, the demonstrations and the models).
        quick: small counts and few epochs (minutes instead of the full run).
        seed: seed of the environment generators and the training.
        per_split: with ``quick``, environments per split (train, val, test) of each type.
        epochs: training epochs (default 400, or 30 with ``quick``).
        eval_count: test environments per type in the evaluation (default: the thesis's).
        workers: parallel workers for recording (default: every core).
        executor: ``local`` or ``ray``.
        replays: replay pages written per stage.
        dagger: DAgger iterations for the 3-layer policy of each stage (0: none; default 1).
        dart: standard deviation of the noise injected into the commands DAgger flies, m/s²
            per axis (0: none); with noise the policy is the variant ``mlp3-dagger-dart``.
        robust_count: test environments per type of the robustness study (Table 8.5;
            default 1 with ``quick``, else 8; 0: no study).
        people: a Stanford Drone Dataset folder for the real-people stages (Table 8.6 and
            the predictor on real walkers); None skips them.
        real_count: Real environments flown (default 8 with ``quick``, else all).
    """

    out: Path = Path("report")
    quick: bool = False
    seed: int = 0
    per_split: tuple[int, int, int] = (8, 3, 3)
    epochs: int | None = None
    eval_count: int | None = None
    workers: int | None = None
    executor: str = "local"
    replays: int = 2
    dagger: int | None = None
    dart: float = 0.0
    robust_count: int | None = None
    people: Path | None = None
    real_count: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def train_epochs(self) -> int:
        return self.epochs if self.epochs is not None else (30 if self.quick else 400)

    @property
    def dagger_iterations(self) -> int:
        return self.dagger if self.dagger is not None else 1

    @property
    def dagger_variant(self) -> str:
        """The DAgger policy's model name: ``mlp3-dagger``, or ``mlp3-dagger-dart``."""
        return "mlp3-dagger-dart" if self.dart > 0 else "mlp3-dagger"

    @property
    def robustness_count(self) -> int:
        if self.robust_count is not None:
            return self.robust_count
        return 1 if self.quick else 8

    def test_count(self) -> int | None:
        if self.eval_count is not None:
            return self.eval_count
        return self.per_split[2] if self.quick else None

    def val_count(self) -> int | None:
        """Validation environments per type for the choice of our variant (None: all)."""
        return self.per_split[1] if self.quick else None


def _key(payload: Any) -> str:
    from .. import __version__

    text = json.dumps({"version": __version__, "payload": payload}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cached_json(cache: Path, stage: str, key: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
    """Load the stage's JSON output if one with this key exists, else compute and store it.

    Returns:
        (the output, whether it came from the cache).
    """
    path = cache / f"{stage}-{_key(key)}.json"
    if path.exists():
        return json.loads(path.read_text()), True
    value = compute()
    atomic_write_text(path, json.dumps(value, default=float))
    return value, False


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _cached_files(
    cache: Path, stage: str, key: Any, compute: Callable[[], Any], files: Callable[[Any], Any]
) -> tuple[Any, bool]:
    """:func:`cached_json` for a stage that also writes files, validated by content.

    When the stage is computed, the sha256 of each of its files is recorded beside its
    JSON (``<stage>-<key>.sha256.json``); on reuse every file must still have that digest.
    A missing, truncated or altered file (or a missing record) rebuilds the stage.
    """
    base = cache / f"{stage}-{_key(key)}"
    record = base.with_name(base.name + ".sha256.json")
    out, hit = cached_json(cache, stage, key, compute)
    if hit:
        try:
            digests = json.loads(record.read_text())
            intact = all(digests.get(str(f)) == file_digest(f) for f in files(out))
        except (OSError, ValueError, AttributeError):
            intact = False
        if intact:
            return out, True
        base.with_name(base.name + ".json").unlink(missing_ok=True)
        out, hit = cached_json(cache, stage, key, compute)
    atomic_write_text(record, json.dumps({str(f): file_digest(f) for f in files(out)}))
    return out, hit


# ----------------------------------------------------------------------------- stages


def _record_jobs(settings: ReproduceSettings, demos: Path) -> list[Any]:
    """Record jobs: every split of every type (quick: the first few of each split)."""
    from ..episodes.record import RecordJob
    from ..world.splits import SPLITS

    types = ("A", "B", "D", "K", "L", "Lab", "Paths", "Collision")
    jobs = []
    for t in types:
        split = SPLITS[t]
        for part, n in zip(PARTS, settings.per_split, strict=True):
            lo, hi = getattr(split, part)
            if hi <= lo:
                continue
            count = hi - lo
            if settings.quick:
                count = min(count, n * (6 if t == "Collision" else 1))
            jobs.append(RecordJob(t, count, settings.seed, demos / t / part, start=lo))
    return jobs


def _episode_files(demos: Path, types: tuple[str, ...]) -> list[Path]:
    files: list[Path] = []
    for t in types:
        files += sorted((demos / t).glob("*/*.parquet"))
    return files


def _train(
    kind: str,
    stage: str,
    dataset_fn: Callable[[], Any],
    models_dir: Path,
    cache: Path,
    key: Any,
    settings: ReproduceSettings,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """Build a dataset and train every model of a kind on it (cached)."""
    from ..learn.datasets import save_dataset
    from ..learn.models import model_filename, save_model
    from ..learn.train import train_all

    def compute() -> dict[str, Any]:
        t0 = time.perf_counter()
        dataset = dataset_fn()
        save_dataset(dataset, cache.parent / "datasets" / f"{kind}-{stage}.npz")
        built = time.perf_counter() - t0
        result = train_all(kind, dataset, epochs=settings.train_epochs, seed=settings.seed)
        files = {}
        for name, model in result.models.items():
            path = save_model(model, models_dir / model_filename(kind, stage, name))
            files[name] = str(path)
        seconds = {
            name: float(m.metadata.get("training", {}).get("wall_time_s", float("nan")))
            for name, m in result.models.items()
        }
        return {
            "metrics": result.metrics,
            "files": files,
            "samples": dataset.counts(),
            "dataset_seconds": built,
            "train_seconds": seconds,
        }

    out, hit = _cached_files(
        cache, f"train-{kind}-{stage}", key, compute, lambda o: o["files"].values()
    )
    log(f"{kind} {stage}: {len(out['files'])} models ({'cached' if hit else 'trained'})")
    return out


def _dagger(
    stage: str,
    types: tuple[str, ...],
    pred_path: str | None,
    models_dir: Path,
    cache: Path,
    key: Any,
    settings: ReproduceSettings,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """DAgger for the 3-layer policy of a stage on its train environments (cached)."""
    from ..learn.dagger import dagger
    from ..learn.datasets import load_dataset
    from ..learn.models import model_filename, save_model
    from ..learn.modelset import load_path_predictor
    from ..learn.train import train_all
    from ..perception.features import ConstantVelocityPredictor
    from ..world.generate import generate

    def compute() -> dict[str, Any]:
        base = load_dataset(cache.parent / "datasets" / f"policy-{stage}.npz")
        train_envs = sorted({(s.env_type, s.index) for s in base.sources if s.split == "train"})
        specs = [generate(t, i, settings.seed) for t, i in train_envs]

        def predictor() -> Any:
            if pred_path is None:
                return ConstantVelocityPredictor()
            return load_path_predictor(pred_path, numpy=False)

        def train(data: Any) -> Any:
            result = train_all("policy", data, epochs=settings.train_epochs, seed=settings.seed,
                               models=["mlp3"])  # fmt: skip
            return result.models["mlp3"]

        t0 = time.perf_counter()
        policy, data, history = dagger(
            base, specs, train, predictor, settings.dagger_iterations, log=log,
            noise=settings.dart, seed=settings.seed,
        )  # fmt: skip
        name = settings.dagger_variant
        path = save_model(policy, models_dir / model_filename("policy", stage, name))
        return {"file": str(path), "history": history, "metrics": policy.metadata["metrics"],
                "samples": data.counts(), "seconds": time.perf_counter() - t0}  # fmt: skip

    out, hit = _cached_files(cache, f"dagger-{stage}", key, compute, lambda o: [o["file"]])
    log(f"dagger {stage}: {len(out['history'])} iterations ({'cached' if hit else 'flown'})")
    return out


def reproduce(settings: ReproduceSettings, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the pipeline and write the report. Returns what was done, with timings."""
    from ..episodes.record import record_many
    from ..evaluation.evaluate import summarise
    from ..learn.datasets import build_collision_dataset, build_path_dataset, build_policy_dataset
    from ..learn.modelset import load_path_predictor
    from ..report.reproduce import write_report
    from .closed_loop import closed_loop
    from .real import real_people
    from .robustness import robustness_by_stage, robustness_rows

    out = settings.out
    cache, demos, models_dir = out / "cache", out / "demos", out / "models"
    timings: dict[str, float] = {}
    base_key = {"seed": settings.seed, "quick": settings.quick, "per_split": settings.per_split}

    # 1. demonstrations (episode files resume one by one)
    t0 = time.perf_counter()
    jobs = _record_jobs(settings, demos)
    summaries = record_many(jobs, workers=settings.workers, executor=settings.executor)
    recorded = sum(s.recorded for s in summaries)
    log(f"demos: {sum(s.episodes for s in summaries)} episodes ({recorded} recorded now)")
    timings["demos"] = time.perf_counter() - t0
    demo_stats = [s.as_dict() for s in summaries]

    def files_key(types: tuple[str, ...]) -> list[str]:
        return [f.name for f in _episode_files(demos, types)]

    learn_key = {**base_key, "epochs": settings.train_epochs}
    learned: dict[tuple[str, str], dict[str, Any]] = {}

    # 2. human path predictor
    t0 = time.perf_counter()
    learned[("predictor", "paths")] = _train(
        "predictor", "paths",
        lambda: build_path_dataset(_episode_files(demos, ("Paths",))),
        models_dir, cache, {**learn_key, "files": files_key(("Paths",))}, settings, log,
    )  # fmt: skip
    timings["predictor"] = time.perf_counter() - t0

    # 3. collision detector
    t0 = time.perf_counter()
    learned[("collision", "collision")] = _train(
        "collision", "collision",
        lambda: build_collision_dataset(_episode_files(demos, ("Collision",))),
        models_dir, cache, {**learn_key, "files": files_key(("Collision",))}, settings, log,
    )  # fmt: skip
    timings["collision"] = time.perf_counter() - t0

    # 4. policies, with the goal feature from the learned 5-layer predictor
    t0 = time.perf_counter()
    pred_path = learned[("predictor", "paths")]["files"].get("mlp5")
    for stage, types in STAGE_TYPES.items():
        learned[("policy", stage)] = _train(
            "policy", stage,
            lambda types=types, stage=stage: build_policy_dataset(
                stage, _episode_files(demos, types),
                predictor=load_path_predictor(pred_path, numpy=False) if pred_path else None,
            ),
            models_dir, cache, {**learn_key, "files": files_key(types), "stage": stage},
            settings, log,
        )  # fmt: skip
    timings["policies"] = time.perf_counter() - t0

    # 4b. DAgger (beyond the thesis): the 3-layer policy flies, the expert labels its states
    t0 = time.perf_counter()
    for stage, types in STAGE_TYPES.items():
        if settings.dagger_iterations == 0:
            break
        key = {**learn_key, "files": files_key(types), "stage": stage,
               "dagger": settings.dagger_iterations, "dart": settings.dart}  # fmt: skip
        learned[("policy", stage)]["dagger"] = _dagger(
            stage, types, pred_path, models_dir, cache, key, settings, log
        )
    timings["dagger"] = time.perf_counter() - t0

    # 5. closed-loop evaluation: validation, choice of our variant, test, showcase episodes
    t0 = time.perf_counter()
    model_keys = {}
    for stage in POLICY_STAGES:
        model_key = {k: v["files"] for k, v in learned.items() if k[0] != "policy"}
        model_key["policy"] = learned[("policy", stage)]["files"]
        model_key["dagger"] = learned[("policy", stage)].get("dagger", {}).get("file")
        model_keys[stage] = model_key
    loop = closed_loop(
        settings.seed, models_dir, out / "episodes", (settings.val_count(), settings.test_count()),
        {**learn_key, "models": model_keys},
        lambda stage, key, compute: cached_json(cache, stage, key, compute), log,
    )  # fmt: skip
    timings["evaluate"] = time.perf_counter() - t0

    # 5b. robustness study (beyond the thesis): every controller under realistic flight
    t0 = time.perf_counter()
    robust: list[dict[str, Any]] = []
    if settings.robustness_count > 0:
        robust = robustness_by_stage(robustness_rows(
            settings.seed, models_dir, settings.robustness_count, settings.quick,
            {**learn_key, "models": model_keys},
            lambda stage, key, compute: cached_json(cache, stage, key, compute), log,
        ))  # fmt: skip
    timings["robustness"] = time.perf_counter() - t0

    # 5c. real people (beyond the thesis): the predictor on real walkers, Table 8.6
    t0 = time.perf_counter()
    real: dict[str, Any] | None = None
    if settings.people is None:
        log("people: no --people PATH given: the real-people stages are skipped")
    else:
        real = real_people(
            settings.people, out, models_dir,
            settings.real_count if settings.real_count is not None else (8 if settings.quick
                                                                          else None),
            settings.quick, settings.seed, {**learn_key, "models": str(model_keys.get("KL"))},
            lambda stage, key, compute: cached_json(cache, stage, key, compute), log,
        )  # fmt: skip
        timings["people"] = time.perf_counter() - t0

    # 6. report: written from the results file alone
    t0 = time.perf_counter()
    results = {
        "settings": {"quick": settings.quick, "seed": settings.seed,
                     "epochs": settings.train_epochs, "replays": settings.replays},
        "summary": summarise_by_stage(loop["test"], summarise),
        "validation": summarise_by_stage(loop["validation"], summarise),
        "chosen": loop["chosen"], "showcase": loop["showcase"], "test_envs": loop["specs"],
        "episodes": loop["test"], "demos": demo_stats, "robustness": robust, "real": real,
        "learning": {f"{k[0]}-{k[1]}": v for k, v in learned.items()},
        "timings_s": timings,
    }  # fmt: skip
    atomic_write_text(out / "results.json", json.dumps(results, default=float, indent=1))
    write_report(out)
    timings["report"] = time.perf_counter() - t0
    atomic_write_text(out / "timings.json", json.dumps(timings, indent=1))
    log(f"report: {out / 'REPORT.md'} and {out / 'index.html'}")
    return {"episodes": len(loop["test"]), "timings_s": timings, "settings": asdict(settings)}


def summarise_by_stage(rows: list[dict[str, Any]], summarise: Callable) -> list[dict[str, Any]]:
    """Summary rows per (stage, environment type, controller)."""
    out = []
    for stage in sorted({r["stage"] for r in rows}):
        for s in summarise([r for r in rows if r["stage"] == stage]):
            out.append({"stage": stage, **s})
    return out
