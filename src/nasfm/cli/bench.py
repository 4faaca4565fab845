"""``nasfm bench``: throughput figures measured in this process."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ._common import user_errors

app = typer.Typer(help="Measure throughput (figures, never pass/fail).", no_args_is_help=True)


@app.command("sim")
def sim(
    batch: int = typer.Option(1024, min=1, help="environments in the batched measurement"),
    steps: int = typer.Option(100, min=1, help="steps per batched measurement"),
    people_only: bool = typer.Option(
        False, "--people-only", help="only the people's forces against the crowd's size"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Environment-steps per second: one C environment alone, a batch of mixed types, the cost
    of contents, and the people's forces (before the cut-off, all pairs, the default)."""
    from rich.console import Console

    from ..bench.sim import bench_people, bench_sim

    console = Console(stderr=True)
    say = console.log
    if people_only:
        result = {"people": bench_people(batch, progress=say)}
    else:
        result = bench_sim(batch=batch, steps_batched=steps, progress=say)
    if as_json:
        print(json.dumps(result))
        return
    if not people_only:
        _print_sim(result, batch)
    print(f"people's forces, batch of {batch} mixed, a crowd beside each (env-steps/s):")
    print("  bots      before   all pairs     default   default/before")
    for row in result["people"]:
        r = row["env_steps_per_s"]
        print(f"  {row['bots']:>4} {r['before']:>11,.0f} {r['all_pairs']:>11,.0f} "
              f"{r['auto']:>11,.0f}   {row['over_before']:>6.2f}x")  # fmt: skip


def _print_sim(result: dict, batch: int) -> None:
    print(f"one C environment alone : {result['steps_per_s_alone']:>12,.0f} steps/s "
          f"({result['realtime_factor_alone']:,.0f}x real time)")  # fmt: skip
    print(f"batch of {batch:<5} mixed  : {result['env_steps_per_s_batched']:>12,.0f} env-steps/s "
          f"({result['realtime_factor_batched']:,.0f}x real time)")  # fmt: skip
    for row in result["flight"]:
        print(f"  flown by the {row['flight']:<9}: {row['env_steps_per_s']:>12,.0f} env-steps/s "
              f"({row['over_ideal']:.2f}x the ideal point mass; sub-steps included)")  # fmt: skip
    print("cost of contents (batch of 256):")
    for row in result["scaling"]:
        print(f"  {row['bots']:>3} bots {row['columns']:>3} columns: "
              f"{row['env_steps_per_s']:>12,.0f} env-steps/s")  # fmt: skip


@app.command("flight")
def flight(
    seconds: float = typer.Option(2.0, min=0.01, help="measuring time per figure, s"),
    batches: str = typer.Option("1,1024", help="drones per measurement, comma-separated"),
    no_rotorpy: bool = typer.Option(False, "--no-rotorpy", help="skip RotorPy"),
) -> None:
    """The flight models alone (sub-steps included) and RotorPy beside them, env-steps/s."""
    from ..sim.flight.bench import main

    sizes = [b.strip() for b in batches.split(",") if b.strip()]
    if not sizes or not all(b.isdigit() and int(b) > 0 for b in sizes):
        raise typer.BadParameter(f"{batches!r}: positive whole numbers, comma-separated",
                                 param_hint="--batches")  # fmt: skip
    main(["--seconds", str(seconds), "--batches", *sizes, *(["--no-rotorpy"] * no_rotorpy)])


@app.command("range")
@user_errors
def range_sensor(
    batch: int = typer.Option(1024, min=1, help="environments in the batch"),
    steps: int = typer.Option(90, min=1, help="steps per closed-loop measurement"),
    h_rays: int | None = typer.Option(
        None, help="rays across the horizontal field of view (default: the sensor's)"
    ),
    v_rays: int | None = typer.Option(
        None, help="rows of rays across the vertical field (default: the sensor's)"
    ),
    rate: float | None = typer.Option(None, help="scans per second, Hz (default: the sensor's)"),
    repeat: int = typer.Option(3, min=1, help="timed passes over the loops (the best counts)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """On-board sensing: range-sensor rays/s, and the step's speed with and without sensing."""
    from rich.console import Console

    from ..bench.range import bench_range
    from ..loaders import validate
    from ..sim.range_sensor import RangeSensorParams

    given = {"h_rays": h_rays, "v_rays": v_rays, "rate": rate}
    sensor = validate(RangeSensorParams, {k: v for k, v in given.items() if v is not None},
                      "nasfm bench range")  # fmt: skip
    console = Console(stderr=True)
    r = bench_range(batch=batch, steps=steps, repeat=repeat, sensor=sensor,
                    progress=lambda m: console.log(m))  # fmt: skip
    if as_json:
        print(json.dumps(r))
        return
    print(f"range sensor, {r['rays_per_scan']} rays per scan at {sensor.rate:g} Hz, "
          f"{batch} environments, {r['threads']} thread(s):")  # fmt: skip
    print(f"  {r['rays_per_s'] / 1e6:8.1f} M rays/s ({r['rays_per_s_exact'] / 1e6:.1f} M "
          f"without noise and dropouts)")  # fmt: skip
    for row in r["steps"]:
        print(f"  {row['loop']:<5} {row['sensing']:<22}: {row['env_steps_per_s']:>10,.0f} "
              f"env-steps/s ({row['over_no_sensing']:.2f}x without sensing)")  # fmt: skip


@app.command("vector-env")
def vector_env(
    batch: int = typer.Option(1024, min=1, help="environments of the vector environment"),
    steps: int = typer.Option(100, min=1, help="steps per measurement"),
    types: str = typer.Option("K", help="environment types, comma-separated (a row each)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """The Gymnasium vector environment: env-steps/s with random actions and with an MLP."""
    from rich.console import Console

    from ..bench.vector_env import bench_vector_env

    names = [t.strip() for t in types.split(",") if t.strip()]
    console = Console(stderr=True)
    r = bench_vector_env(batch=batch, steps=steps, env_types=names,
                         progress=lambda m: console.log(m))  # fmt: skip
    if as_json:
        print(json.dumps(r))
        return
    for row in r["vector"]:
        print(f"CompanionVectorEnv, {batch} {row['env_type']} environments: "
              f"{row['random']['env_steps_per_s']:>10,.0f} env-steps/s random actions, "
              f"{row['mlp']['env_steps_per_s']:>10,.0f} with an MLP, bare step "
              f"{row['bare_step_env_steps_per_s']:,.0f}")  # fmt: skip
    s, sb3 = r["sync_vector_env"], r["sb3_dummy_vec_env"]
    print(f"Gymnasium SyncVectorEnv of {s['num_envs']} CompanionEnv: "
          f"{s['env_steps_per_s']:,.0f} env-steps/s")  # fmt: skip
    print(
        "stable-baselines3 DummyVecEnv of the same: "
        + (f"{sb3['env_steps_per_s']:,.0f} env-steps/s" if sb3["installed"] else "not installed")
    )
    print(f"load average before/after: {r['load_before']:.2f} / {r['load_after']:.2f}")


@app.command("models")
@user_errors
def models(
    models_dir: Path | None = typer.Option(
        None, "--models", help="folder of saved models (default: untrained ones built here)"
    ),
    calls: int = typer.Option(2000, min=10, help="controller steps timed, one drone"),
    batch: int = typer.Option(65_536, min=1, help="samples per batched policy call"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Learned controller: one step for one drone (µs) and batched policy samples/s."""
    from rich.console import Console

    from ..bench.models import bench_models

    console = Console(stderr=True)
    r = bench_models(models_dir, calls=calls, batch=batch, progress=lambda m: console.log(m))
    if as_json:
        print(json.dumps(r))
        return
    step, paths = r["single_step"], r["batched"]["paths"]
    print(f"models: {r['models']['policy']}, {r['models']['predictor']}, "
          f"{r['models']['collision']} ({r['models']['source']})")  # fmt: skip
    print(f"controller step, one drone ({step['env']}, median of {calls}):")
    for name, key in (("numpy", "numpy"), ("torch", "torch")):
        s = step[key]
        parts = ", ".join(f"{k} {v:.0f}" for k, v in s["components_us"].items())
        print(f"  {name:<5}: {s['step_us']:>8.1f} µs  (p90 {s['step_p90_us']:.0f}; {parts})")
    print(f"batched policy inference ({batch} samples):")
    for name, p in paths.items():
        print(f"  {name:<13}: {p['samples_per_s']:>14,.0f} samples/s ({p['threads']} thread(s))")
    print("training, ms per step (batch 512, one thread):")
    for name, t in r["training_ms_per_step"].items():
        print(f"  {name:<5}: fused {t['fused_ms']:.2f}  torch {t['torch_ms']:.2f}  "
              f"({t['ratio']:.1f}x)")  # fmt: skip
    print(f"load average before/after: {r['load_before']:.2f} / {r['load_after']:.2f}")


@app.command("demos")
def demos(
    full: bool = typer.Option(True, "--full/--no-full", help="also time the whole thesis set"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Demonstrations per minute per core, per type, and the wall time of the whole set."""
    from rich.console import Console

    from ..bench.demos import bench_demos

    console = Console(stderr=True)
    result = bench_demos(full=full, say=lambda m: console.log(m))
    if as_json:
        print(json.dumps(result, default=float))
        return
    for row in result["rates"]:
        print(f"{row.get('env_type', '?'):>10} {row.get('controller', ''):>9}: "
              f"{row.get('demos_per_min_per_core', float('nan')):8.1f} demos/min/core")  # fmt: skip
    if "whole_set" in result:
        ws = result["whole_set"]
        print(f"whole thesis set: {ws['episodes']} episodes in {ws['wall_s'] / 60:.1f} min "
              f"({ws['workers']} workers)")  # fmt: skip
