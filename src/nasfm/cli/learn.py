"""``nasfm dataset build``, ``nasfm train`` and ``nasfm learn rl``: demonstrations -> datasets
-> models -> models fine-tuned by reinforcement learning."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from ..stages import STAGES as _STAGES
from ..stages import get_stage
from ._common import choice, metavar, user_errors

__all__ = ["dataset_app", "learn_app", "train"]

dataset_app = typer.Typer(
    help="Build learning datasets (policy, path predictor, collision) from episode files.",
    no_args_is_help=True,
)

learn_app = typer.Typer(
    help="Fine-tune trained models: reinforcement learning in the batched simulator.",
    no_args_is_help=True,
)

#: ``--stage`` choices.
STAGES = tuple(_STAGES)
#: ``nasfm learn rl --stage`` choices (PPOConfig's defaults kept literal: --help needs no torch).
POLICY_STAGES = tuple(n for n, s in _STAGES.items() if s.kind == "policy")
RL_DEFAULT_STEPS = 200_000
RL_DEFAULT_ENVS = 256
RL_DEFAULT_HANDOVER = 30.0
KINDS = ("policy", "predictor", "collision")
#: TrainConfig().epochs (kept literal so --help needs no torch; a test checks they agree).
DEFAULT_EPOCHS = 400


def _episode_files(stage: str, items: list[Path]) -> list[Path]:
    """The episode files of the stage's types: ``DIR/<TYPE>-*.parquet`` of each folder."""

    types = get_stage(stage).train_types
    files: list[Path] = []
    for item in items:
        if item.is_dir():
            found = sorted(f for t in types for f in item.glob(f"{t}-*.parquet") if f.is_file())
            if not found:
                patterns = ", ".join(f"{t}-*.parquet" for t in types)
                raise FileNotFoundError(f"{item}: no episode files of stage {stage} ({patterns})")
            files += found
        elif item.is_file():
            files.append(item)
        else:
            raise FileNotFoundError(f"{item}: no such file or directory")
    return files


@dataset_app.command("build")
@user_errors
def build(
    stage: str = typer.Option(
        ...,
        "--stage",
        "-s",
        callback=choice(STAGES),
        metavar=metavar(STAGES),
        help="what the dataset is for",
    ),
    episodes: list[Path] = typer.Option(
        ...,
        "--episodes",
        "-e",
        help="--episodes DIR [DIR ...]: folders of <TYPE>-<iiii>.parquet episode files "
        "(or single files); only the stage's types are read",
    ),
    more: list[Path] | None = typer.Argument(
        None, metavar="DIR", help="more folders or files, after those of --episodes"
    ),
    out: Path = typer.Option(..., "--out", "-o", help="the dataset file to write (.npz)"),
    predictor: Path | None = typer.Option(
        None, "--predictor", help="policy stages: a trained path predictor model for f_g"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
) -> None:
    """Build a dataset: policy (AB, D, KL, Lab), path predictor (paths) or collision."""
    from ..io_utils import check_output
    from ..learn.datasets import build_dataset, save_dataset

    stage_name = stage
    check_output(out)
    files = _episode_files(stage_name, [*episodes, *(more or [])])
    ds = build_dataset(stage_name, files, predictor)
    save_dataset(ds, out)
    summary = {
        "dataset": str(out),
        "kind": str(ds.kind),
        "stage": ds.stage,
        "layout": str(ds.layout),
        "features": len(ds.feature_names),
        "episodes": len(ds.sources),
        "samples": ds.counts(),
        "predictor": ds.predictor,
        "sha256": ds.sha256,
    }
    if as_json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:>10}: {value}")


@user_errors
def train(
    kind: str = typer.Argument(
        ..., callback=choice(KINDS), metavar=metavar(KINDS), help="what to train"
    ),
    dataset: Path = typer.Option(..., "--dataset", "-d", help="a dataset file (nasfm dataset)"),
    out: Path = typer.Option(
        ..., "--out", "-o", help="folder for <kind>-<stage>-<model>.npz model files"
    ),
    models: str | None = typer.Option(
        None, "--models", "-m", help="comma-separated model names (default: all of the kind)"
    ),
    epochs: int | None = typer.Option(
        None, "--epochs", min=1, help=f"passes over the train split (default: {DEFAULT_EPOCHS})"
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of weights, dropout, shuffling"),
    early_stopping: bool = typer.Option(
        False, "--early-stopping", help="stop when the validation loss stops improving"
    ),
    threads: int = typer.Option(1, "--threads", min=1, help="torch CPU threads"),
    as_json: bool = typer.Option(False, "--json", help="print the metrics as one JSON object"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
) -> None:
    """Train every model of a kind on a dataset; save them and print the metrics table."""
    from ..io_utils import atomic_write_text, check_output, safe_child
    from ..learn.datasets import load_dataset
    from ..learn.models import save_model
    from ..learn.train import TrainConfig, train_all

    check_output(out, folder=True)
    ds = load_dataset(dataset)
    metrics = safe_child(out, f"{kind}-{ds.stage}-metrics", f"{dataset}: stage", ".json")
    names = [m.strip() for m in models.split(",") if m.strip()] if models else None
    config = TrainConfig(early_stopping=early_stopping, threads=threads)
    result = train_all(
        kind,
        ds,
        epochs=epochs,
        seed=seed,
        models=names,
        config=config,
        progress=not (quiet or as_json),
    )
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, model in result.models.items():
        model.metadata["dataset"]["path"] = str(dataset)
        files[name] = str(save_model(model, out))
    report = {
        "dataset": str(dataset),
        "kind": kind,
        "stage": ds.stage,
        "models": {
            name: {
                "file": files[name],
                "parameters": m.metadata["parameters"],
                "wall_time_s": m.metadata["training"]["wall_time_s"],
                "metrics": result.metrics[name],
            }
            for name, m in result.models.items()
        },
    }
    atomic_write_text(metrics, json.dumps(report, indent=2))
    if as_json:
        print(json.dumps(report))
    else:
        _print_table(report)


def _print_table(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    classifier = report["kind"] == "collision"
    table = Table(title=f"{report['kind']} {report['stage']}: {report['dataset']}")
    for col in ("model", "params", "time s"):
        table.add_column(col, justify="right")
    parts = ("train", "val", "test")
    if classifier:
        cols = [f"acc {p}" for p in parts] + ["prec test", "recall test", "AUC test"]
    else:
        cols = [f"MSE {p}" for p in parts] + ["skill test"]
    for col in cols:
        table.add_column(col, justify="right")
    for name, row in report["models"].items():
        m = row["metrics"]

        def get(part: str, key: str, m: dict = m) -> float:
            return m.get(part, {}).get(key, float("nan"))

        if classifier:
            values = [f"{100 * get(p, 'accuracy'):.3f}%" for p in parts]
            values += [f"{get('test', k):.3f}" for k in ("precision", "recall", "roc_auc")]
        else:
            values = [f"{get(p, 'mse'):.5g}" for p in parts] + [f"{get('test', 'skill'):.4f}"]
        table.add_row(name, str(row["parameters"]), f"{row['wall_time_s']:.1f}", *values)
    Console().print(table)


@learn_app.command("rl")
@user_errors
def rl(
    model: Path = typer.Option(..., "--model", "-m", help="a trained policy model file (.npz)"),
    stage: str = typer.Option(
        ...,
        "--stage",
        "-s",
        callback=choice(POLICY_STAGES),
        metavar=metavar(POLICY_STAGES),
        help="the policy stage: it trains among the stage's train types",
    ),
    steps: int = typer.Option(RL_DEFAULT_STEPS, "--steps", min=1, help="environment-steps"),
    envs: int = typer.Option(RL_DEFAULT_ENVS, "--envs", min=1, help="environments in the batch"),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of the weights, noise and resets"),
    env_seed: int = typer.Option(0, "--env-seed", min=0, help="the environments' generator seed"),
    handover: float = typer.Option(
        RL_DEFAULT_HANDOVER,
        "--handover",
        min=0.0,
        help="s: each environment first flown by the base policy for a random 0..S s",
    ),
    realistic: float = typer.Option(
        0.0,
        "--realistic",
        help="the part of the batch, in [0, 1], flown under randomised quadrotor + motion "
        "capture + gusts (vehicle parameters and command latency drawn per group, "
        "nasfm.learn.rl_envs); the rest flies the ideal simulator",
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", help="the model file to write, or a folder; the curve beside it"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the result as one JSON object"),
) -> None:
    """Fine-tune a policy by PPO: base + residual, saved as one policy model and its curve."""
    from ..io_utils import check_output
    from ..learn.rl import PPOConfig, fine_tune_file

    if not 0.0 <= realistic <= 1.0:  # also NaN
        raise ValueError(f"--realistic {realistic}: a part of the batch, in [0, 1]")
    check_output(out, folder=out.is_dir())
    config = PPOConfig(steps=steps, num_envs=envs, seed=seed, env_seed=env_seed,
                       handover_s=handover, realistic=realistic)  # fmt: skip
    log = None if as_json else print
    path, curve_path, curve = fine_tune_file(model, stage, out, config, log=log)
    result = {"model": str(path), "curve": str(curve_path), "updates": len(curve),
              "env_steps": curve[-1]["env_steps"], "wall_s": curve[-1]["wall_s"]}  # fmt: skip
    print(json.dumps(result) if as_json else f"wrote {path} and {curve_path}")
