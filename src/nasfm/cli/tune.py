"""``nasfm tune``: tune controller parameters on validation environments."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from ._common import user_errors

app = typer.Typer(
    help="Tune controller parameters on validation environments (never test ones).",
    no_args_is_help=True,
)


def _describe(scores: dict) -> str:
    return (
        f"objective {scores['objective']:.4f} (metric {scores['mean_metric']:.4f}, "
        f"{scores['contacts']} contacts in {scores['episodes']} episodes)"
    )


@app.command("asfm")
@user_errors
def asfm(
    env_type: str = typer.Option(..., "--type", help="environment type, e.g. A, D, L, Lab"),
    out: Path = typer.Option(..., "--out", help="where to write the tuned parameters (YAML)"),
    trials: int = typer.Option(30, min=1, help="parameter sets to try, the starting one included"),
    count: int = typer.Option(
        None, min=1, help="use the first COUNT validation environments (default: all)"
    ),
    seed: int = typer.Option(0, min=0, help="seed of the TPE sampler"),
    env_seed: int = typer.Option(0, "--env-seed", min=0, help="seed of the environment set"),
    base: Path = typer.Option(
        None, "--base", help="starting parameters, YAML (default: the built-in defaults)"
    ),
    quiet: bool = typer.Option(False, "--quiet", help="no line per trial on stderr"),
) -> None:
    """Tune the ASFM baseline and write its parameters; prints the score before/after."""
    from ..control.asfm import load_params, save_params
    from ..evaluation.tune import tune_asfm

    def progress(number: int, row: dict) -> None:
        if not quiet:
            print(f"trial {number:>3}: {_describe(row)}", file=sys.stderr)

    start = load_params(base) if base is not None else None
    params, report = tune_asfm(
        env_type, trials, seed, count, env_seed=env_seed, base=start, on_trial=progress
    )
    comment = (
        f"tuned by `nasfm tune asfm` on {env_type} validation environments "
        f"{report['val_indices']} (env seed {env_seed}), {trials} trials, sampler seed {seed}\n"
        f"before: {_describe(report['default'])}\n"
        f"after:  {_describe(report['best'])} (trial {report['best_trial']})"
    )
    save_params(params, out, comment)
    n = report["default"]["episodes"]
    print(f"validation ({env_type}, {n} environments) before: {_describe(report['default'])}")
    print(f"validation ({env_type}, {n} environments) after:  {_describe(report['best'])}")
    print(f"wrote {out}")
