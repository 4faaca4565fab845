"""``nasfm env``: generate environment files and validate them."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from ..world.generate import DEFAULT_COUNTS, ENV_TYPE_NAMES, env_name, generate
from ..world.spec import load_env, save_env
from ._common import choice, error_line, metavar, user_errors

__all__ = ["app"]

app = typer.Typer(
    help="Generate environment files of the thesis's types and validate hand-written ones.",
    no_args_is_help=True,
)

#: The type cut out of imported recordings of real people (``--type Real --people DIR``).
REAL = "Real"

#: ``--type`` choices: every generated type, all of them, or Real.
TYPE_CHOICES = (*ENV_TYPE_NAMES, "all", REAL)

#: Below this many files no progress bar is drawn.
_PROGRESS_FROM = 20


@app.command("generate")
@user_errors
def generate_cmd(
    env_type: str = typer.Option(
        ...,
        "--type",
        "-t",
        callback=choice(TYPE_CHOICES),
        metavar=metavar(TYPE_CHOICES),
        help="Environment type to generate, or 'all' for every type.",
    ),
    out: Path = typer.Option(
        ..., "--out", "-o", file_okay=False, help="Folder to write <TYPE>-<INDEX>.yaml files into."
    ),
    count: int | None = typer.Option(
        None,
        "--count",
        "-n",
        min=1,
        help="Environments per type (default: the thesis's count of the type).",
    ),
    seed: int = typer.Option(0, "--seed", "-s", min=0, help="Seed of the set."),
    start: int = typer.Option(0, "--start", min=0, help="Index of the first environment."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
    people: Path | None = typer.Option(
        None, "--people", help="With --type Real: a folder of `nasfm people import` recordings."
    ),
    window: float = typer.Option(
        20.0, "--window", min=2.0, max=600.0, help="With --type Real: episode length, s."
    ),
) -> None:
    """Write environments START … START+COUNT-1 of a type to OUT, one YAML file each.

    The files are a pure function of (type, index, seed): rerunning with the same
    seed rewrites byte-identical files. Each file is written atomically, so an
    interrupted run leaves only whole files. ``--type Real`` cuts episodes out of
    recorded scenes instead (``--people DIR``): one walker is the companion, the people
    around it the bots, all moving exactly along their recordings; the walkers are taken in
    an order drawn with the seed, and each file is written as soon as it is cut.
    """
    from ..io_utils import check_output

    check_output(out, folder=True)
    if (env_type == REAL) != (people is not None):
        raise ValueError("--people goes with --type Real (and --type Real needs --people DIR)")
    if env_type == REAL:
        _write_real(people, out, count, window, quiet, start, seed)
        return
    types = list(ENV_TYPE_NAMES) if env_type == "all" else [env_type]
    jobs = [
        (t, i)
        for t in types
        for i in range(start, start + (count if count is not None else DEFAULT_COUNTS[t]))
    ]
    progress = _progress(quiet or len(jobs) < _PROGRESS_FROM)
    with progress:
        task = progress.add_task("generating", total=len(jobs))
        for env_type_name, index in jobs:
            spec = generate(env_type_name, index, seed)
            save_env(spec, out / f"{env_name(env_type_name, index)}.yaml")
            progress.advance(task)
    if not quiet:
        typer.echo(f"wrote {len(jobs)} environment file(s) to {out}")


def _progress(disable: bool) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
        disable=disable,
    )


def _write_real(
    people: Path, out: Path, count: int | None, window: float, quiet: bool, start: int, seed: int
) -> None:
    """Cut environments START ... START+COUNT-1 out of the recordings, writing each as built."""
    import itertools

    import numpy as np

    from ..io_utils import safe_child
    from ..people.real import companions, iter_real_envs, real_name
    from ..people.tracks import RATE_HZ, load_recording, people_files

    files = people_files(people)
    recs = [load_recording(f) for f in files]
    for f, rec in zip(files, recs, strict=True):  # every name refused before a file is written
        safe_child(out, real_name(rec, 0), f"{f}: scene", ".yaml")
    pieces = companions(recs, window_s=window, seed=seed)
    if len(pieces) <= start:
        longest = max((int(np.diff(r.piece_bounds()).max(initial=0)), r.source) for r in recs)
        raise ValueError(
            f"{people}: --window: no walker is recorded walking for {window:g} s"
            + (f" beyond the first {len(pieces)} (--start {start})" if pieces else "")
            + f" (the longest piece: {longest[0] / RATE_HZ:.1f} s, in {longest[1]}): "
            "no Real environment"
        )  # fmt: skip
    envs = iter_real_envs(recs, window_s=window, start=start, seed=seed, pieces=pieces)
    total = min(len(pieces) - start, count or len(pieces))
    written = 0
    with _progress(quiet or total < _PROGRESS_FROM) as progress:
        task = progress.add_task("cutting", total=total)
        for spec in itertools.islice(envs, count):
            save_env(spec, out / f"{spec.meta.name}.yaml")
            written += 1
            progress.advance(task)
    if not quiet:
        typer.echo(f"wrote {written} Real environment file(s) to {out}")


@app.command("validate")
def validate_cmd(
    files: list[Path] = typer.Argument(..., help="Environment files (YAML) to check."),
) -> None:
    """Check environment files: print "ok FILE" for each good one, the reason for each bad one.

    Every file is checked, also after a bad one; the exit status is 1 if any was bad. A
    reason is one line on stderr that names the file, the field (or line) and what is wrong.
    """
    bad = 0
    for path in files:
        try:
            load_env(path)
        except (ValueError, OSError) as exc:  # EnvFileError, and anything the reader missed
            line = error_line(exc)
            typer.echo(line if line.startswith(str(path)) else f"{path}: {line}", err=True)
            bad += 1
        else:
            typer.echo(f"ok {path}")
    if bad:
        raise typer.Exit(1)
