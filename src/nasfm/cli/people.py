"""``nasfm people``: import real walkers, and the path predictor on them."""

from __future__ import annotations

import json
import time
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from ._common import user_errors, warn

__all__ = ["app"]

app = typer.Typer(
    help="Real people: import recorded walkers (SDD, CSV); path predictors on real scenes.",
    no_args_is_help=True,
)

FormatChoice = Enum("FormatChoice", {k: k for k in ("sdd", "csv")}, type=str)


@app.command("import")
@user_errors
def import_(
    paths: list[Path] = typer.Argument(..., help="SDD folders or annotations.txt files; CSVs"),
    fmt: FormatChoice = typer.Option(..., "--format", "-f", help="sdd or csv"),
    out: Path = typer.Option(..., "--out", "-o", help="folder of the Parquet files to write"),
    label: list[str] | None = typer.Option(
        None, "--label", help="SDD: labels to keep (repeatable; default Pedestrian)"
    ),
    scene: str | None = typer.Option(None, "--scene", help="CSV: the scene (default: file stem)"),
    max_gap: float | None = typer.Option(
        None,
        "--max-gap",
        help="CSV: s between samples that counts as a gap (default 1.5 x median, capped)",
    ),
    split_jumps: bool = typer.Option(
        False,
        "--split-jumps",
        help="SDD: cut a walk where its box jumps faster than any person runs (an id swap in "
        "the annotations), as at a gap, instead of refusing the video",
    ),
    as_json: bool = typer.Option(False, "--json", help="print the summary as one JSON object"),
) -> None:
    """Import recorded walkers: 30 Hz pieces (gaps kept), one Parquet file per input file."""
    from ..io_utils import check_output, safe_child
    from ..people.importers import check_max_gap, find_sdd_files, read_csv, read_sdd
    from ..people.tracks import save_recordings

    t0 = time.perf_counter()
    check_output(out, folder=True)
    if scene is not None:
        safe_child(out, scene, "--scene", ".parquet")
    if max_gap is not None:
        check_max_gap(max_gap, "--max-gap")
    if fmt.value == "sdd":
        labels = tuple(label or ("Pedestrian",))
        recs = [read_sdd(f, labels, split_jumps=split_jumps) for f in find_sdd_files(paths)]
    else:
        missing = [p for p in paths if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"{missing[0]}: no such file")
        recs = [read_csv(p, scene, max_gap) for p in paths]
    recs = _with_pieces(recs)
    save_recordings(recs, out)
    summary = {
        "out": str(out),
        "files": len(recs),
        "scenes": sorted({r.scene for r in recs}),
        "pieces": sum(r.pieces for r in recs),
        "ticks": sum(int(r.piece.size) for r in recs),
        "seconds": round(time.perf_counter() - t0, 3),
    }
    if as_json:
        print(json.dumps(summary))
    else:
        print(f"{summary['files']} files, {len(summary['scenes'])} scenes, "
              f"{summary['pieces']} pieces, {summary['ticks']} ticks at 30 Hz -> {out} "
              f"({summary['seconds']:.1f} s)")  # fmt: skip


def _with_pieces(recs: list) -> list:
    """The recordings that hold a piece; a warning for each that holds none (all: an error)."""
    kept = [r for r in recs if r.pieces]
    empty = [r for r in recs if not r.pieces]

    def why(r: Any) -> str:
        gap = r.info.get("max_gap_s")
        return f"{r.source}: no person is recorded long enough for a piece (gaps: over {gap:g} s)"

    if not kept:
        raise ValueError(f"{why(empty[0])}: nothing to import")
    for r in empty:
        warn(f"{why(r)}: skipped")
    return kept


@app.command("predictors")
@user_errors
def predictors(
    people: Path = typer.Option(..., "--people", help="folder written by nasfm people import"),
    out: Path = typer.Option(..., "--out", "-o", help="folder of the table, choice and models"),
    sim: Path | None = typer.Option(
        None, "--sim", help="folder of recorded Paths episodes (default: fly a small set here)"
    ),
    val: list[str] | None = typer.Option(None, "--val", help="validation scene (repeatable)"),
    test: list[str] | None = typer.Option(None, "--test", help="test scene (repeatable)"),
    epochs: int = typer.Option(30, min=1, help="most epochs (early stopping on val)"),
    stride: int = typer.Option(3, min=1, help="ticks between two samples of a piece"),
    seed: int = typer.Option(0, min=0, help="seed of the scene draw and the training"),
    cross: bool = typer.Option(False, "--cross", help="also leave each scene out in turn"),
    transfer: bool = typer.Option(
        True,
        "--transfer/--no-transfer",
        help="choose the controller's predictor by the worst scene held out of training "
        "(every scene left out in turn; shrunk toward constant velocity)",
    ),
    model: list[str] | None = typer.Option(
        None, "--model", help="linear, mlp3, mlp5 (repeatable; default all three)"
    ),
) -> None:
    """Train the path predictors on real / simulated / both, score per held-out scene, choose."""
    from rich.console import Console

    from ..people.study import run_study

    console = Console(stderr=True)
    doc = run_study(
        people,
        out,
        sim,
        val,
        test,
        epochs,
        stride,
        seed=seed,
        cross=cross,
        transfer=transfer,
        models=tuple(model or ("linear", "mlp3", "mlp5")),
        log=console.log,
    )
    c = doc["chosen"]
    print(f"chosen: {c['name']} ({c['reason']}); test scenes: {c['test_ratio']:.3f} x cv MSE")
    print(f"wrote {out / 'predictors.md'}, {out / 'predictors.json'}, {out / 'chosen.json'}")
    if transfer:
        print(f"every held-out scene: {out / 'transfer.md'}; chosen model: {c['file'] or 'cv'}")
