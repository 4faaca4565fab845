"""``nasfm export onnx|bag``, ``nasfm import bag``, ``nasfm ros controller|sim|bench``,
``nasfm ros2 controller|sim|run|bench``: deployment."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import typer

from ..deploy.node_params import BOTH_PARAMS, CONTROLLER_PARAMS, SIM_PARAMS, help_text
from ._common import (
    choice,
    conditions_of,
    fail,
    flight_option,
    latency_option,
    sensing_option,
    user_errors,
    warn,
    wind_option,
)

export_app = typer.Typer(help="Export models (ONNX) and episodes (ROS bags).", no_args_is_help=True)
import_app = typer.Typer(help="Import recorded ROS bags as episodes.", no_args_is_help=True)
ros_app = typer.Typer(
    help="ROS 1 nodes: the controller and the simulator (needs ROS 1's rospy).",
    no_args_is_help=True,
)
ros2_app = typer.Typer(
    help="ROS 2 (Jazzy) nodes: the controller and the simulator (pip install 'nasfm[ros2]').",
    no_args_is_help=True,
)
#: The node commands pass what they do not know to ROS (ROS 1's ``_name:=value``, ROS 2's
#: ``--ros-args ...``).
_ROS_ARGS = {"allow_extra_args": True, "ignore_unknown_options": True}


@export_app.command("onnx")
@user_errors
def export_onnx(
    model_dir: Path = typer.Argument(..., help="folder of model files (.npz)", show_default=False),
    out: Path = typer.Option(..., "--out", "-o", help="folder for the .onnx files"),
) -> None:
    """Write one ONNX file per model (standardisation folded in, layout in the metadata)."""
    from ..deploy.onnx import export_folder  # the exporter needs onnx and the training stack

    for path in export_folder(model_dir, out):
        print(path)


@export_app.command("bag")
@user_errors
def export_bag(
    episode: Path = typer.Argument(..., help="episode file (Parquet)", show_default=False),
    out: Path = typer.Option(
        ..., "--out", "-o", help="the bag to write: .bag (ROS 1) or .mcap (ROS 2, rosbag2 in MCAP)"
    ),
    command: str = typer.Option(
        "acceleration",
        "--command",
        callback=choice(("acceleration", "velocity")),
        metavar="acceleration|velocity",
        help="the commands as AccelStamped (the episode's) or as Twist velocity setpoints "
        "(what the controller's velocity mode sends)",
    ),
    cmd_topic: str | None = typer.Option(
        None, "--cmd-topic", help="their topic (default: /cmd_accel or /cmd_vel)"
    ),
) -> None:
    """Write a ROS bag: odometry of every agent, the commands and the obstacle markers."""
    from ..deploy.bag import write_bag  # rosbags: optional (the bag extra)
    from ..episodes.store import load_episode

    write_bag(load_episode(episode), out, command=command, cmd_topic=cmd_topic)
    print(out)


@import_app.command("bag")
@user_errors
def import_bag(
    bag: Path = typer.Argument(
        ..., help="a ROS 1 .bag, a ROS 2 .mcap or rosbag2 folder", show_default=False
    ),
    env: Path | None = typer.Option(
        None, "--env", help="environment file (default: the one stored in the bag)"
    ),
    cmd_topic: str | None = typer.Option(
        None,
        "--cmd-topic",
        help="the command topic: AccelStamped (acceleration) or Twist (body-frame velocity "
        "setpoint) (default: /cmd_accel, else /cmd_vel)",
    ),  # fmt: skip
    out: Path = typer.Option(..., "--out", "-o", help="the episode file to write (Parquet)"),
) -> None:
    """Read a recorded bag (odometry of the drone and the people, the commands) into an
    episode."""
    from ..deploy.bag_read import read_bag  # rosbags: optional (the bag extra)
    from ..episodes.store import save_episode
    from ..world.spec import load_env

    given = load_env(env) if env is not None else None
    save_episode(read_bag(bag, given, cmd_topic=cmd_topic, say=warn), out)
    print(out)


@ros_app.command("controller", context_settings=_ROS_ARGS,
                 epilog=help_text(CONTROLLER_PARAMS, 1))  # fmt: skip
@user_errors
def ros_controller(
    ctx: typer.Context,
    models: Path = typer.Option(..., "--models", help="folder of .onnx (or .npz) model files"),
    env: Path = typer.Option(..., "--env", help="environment file: obstacles, bounds, bots"),
) -> None:
    """Run the controller node (topic names and settings are ROS parameters, ``_name:=value``)."""
    try:
        from ..deploy.ros_controller import main  # rospy: ROS 1 from Debian, optional
    except ImportError as exc:
        fail(str(exc))
    main(models, env, ctx.args)


@ros_app.command("sim", context_settings=_ROS_ARGS, epilog=help_text(SIM_PARAMS, 1))
@user_errors
def ros_sim(
    ctx: typer.Context,
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the episode here"),
    flight: str | None = flight_option(file=True),
    sensing: str | None = sensing_option(file=True),
    wind: str | None = wind_option(file=True),
    latency: int | None = latency_option(file=True),
) -> None:
    """Run this project's simulator as a ROS node; print the episode's summary at the end."""
    from ..world.spec import load_env

    # resolved over the file's flight: block here, as every command does (one rule)
    flown = conditions_of(flight, sensing, wind, latency, load_env(env_file), env_file)
    try:
        from ..deploy.ros_sim import main  # rospy: ROS 1 from Debian, optional
    except ImportError as exc:
        fail(str(exc))
    print(f"flown: {flown.summary}", file=sys.stderr)
    main(env_file, out, ctx.args, flown.conditions, flown.summary)


@ros_app.command("bench")
@user_errors
def ros_bench(
    models: Path = typer.Option(..., "--models", help="folder of .onnx and .npz model files"),
    env: Path = typer.Option(..., "--env", help="environment file"),
    rate: float = typer.Option(100.0, "--rate", help="odometry rate published, Hz"),
    seconds: float = typer.Option(10.0, "--seconds", help="measured time, s"),
    policy: str = typer.Option(
        None, "--policy", help="the policy's name or file stem (default: the env type's stage's)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Time the controller: the core in process, and the ROS node end to end (roscore here)."""
    from ..bench.ros import bench_core, bench_ros  # rospy: ROS 1 from Debian, optional

    figures = {
        **bench_core(models, env, policy=policy),
        **bench_ros(models, env, rate, seconds, policy=policy),
    }
    _print_figures(figures, as_json)


def _print_figures(figures: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:>22}: {value:.3f}" if isinstance(value, float) else f"{key:>22}: {value}")


def _ros2(module: str):
    """A ROS 2 node module, or the one line that says how to install ROS 2."""
    try:  # the ROS 2 modules need rclpy: optional (the ros2 extra)
        return importlib.import_module(f"nasfm.deploy.{module}")
    except ImportError as exc:
        fail(str(exc))


@ros2_app.command("controller", context_settings=_ROS_ARGS,
                  epilog=help_text(CONTROLLER_PARAMS, 2))  # fmt: skip
@user_errors
def ros2_controller(
    ctx: typer.Context,
    models: Path = typer.Option(..., "--models", help="folder of .onnx (or .npz) model files"),
    env: Path = typer.Option(..., "--env", help="environment file: obstacles, bounds, bots"),
) -> None:
    """Run the controller node (parameters and remappings after --ros-args)."""
    _ros2("ros2_controller").main(models, env, ctx.args)


@ros2_app.command("sim", context_settings=_ROS_ARGS, epilog=help_text(SIM_PARAMS, 2))
@user_errors
def ros2_sim(
    ctx: typer.Context,
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the episode here"),
    flight: str | None = flight_option(file=True),
    sensing: str | None = sensing_option(file=True),
    wind: str | None = wind_option(file=True),
    latency: int | None = latency_option(file=True),
) -> None:
    """Run this project's simulator as a ROS 2 node; print the episode's summary at the end."""
    from ..world.spec import load_env

    flown = conditions_of(flight, sensing, wind, latency, load_env(env_file), env_file)
    module = _ros2("ros2_sim")
    print(f"flown: {flown.summary}", file=sys.stderr)
    module.main(env_file, out, ctx.args, flown.conditions, flown.summary)


@ros2_app.command("run", context_settings=_ROS_ARGS,
                  epilog=help_text(BOTH_PARAMS, 2))  # fmt: skip
@user_errors
def ros2_run(
    ctx: typer.Context,
    env_file: Path = typer.Argument(..., help="environment file (YAML)", show_default=False),
    models: Path = typer.Option(..., "--models", help="folder of .onnx (or .npz) model files"),
    out: Path | None = typer.Option(None, "--out", "-o", help="write the episode here"),
    flight: str | None = flight_option(file=True),
    sensing: str | None = sensing_option(file=True),
    wind: str | None = wind_option(file=True),
    latency: int | None = latency_option(file=True),
) -> None:
    """Run the controller and the simulator nodes together (one process, over DDS); print the
    episode's summary at the end."""
    from ..world.spec import load_env

    flown = conditions_of(flight, sensing, wind, latency, load_env(env_file), env_file)
    module = _ros2("ros2_sim")
    print(f"flown: {flown.summary}", file=sys.stderr)
    module.run(models, env_file, out, ctx.args, flown.conditions, flown.summary)


@ros2_app.command("bench")
@user_errors
def ros2_bench(
    models: Path = typer.Option(..., "--models", help="folder of .onnx model files"),
    env: Path = typer.Option(..., "--env", help="environment file"),
    rate: float = typer.Option(200.0, "--rate", help="odometry rate published, Hz"),
    seconds: float = typer.Option(10.0, "--seconds", help="measured time, s"),
    policy: str = typer.Option(
        None, "--policy", help="the policy's name or file stem (default: the env type's stage's)"
    ),
    domain: int = typer.Option(
        None, "--domain", min=0, max=101, help="DDS domain (default: 10 + pid % 90)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Time the controller: the core in process (.onnx), and the ROS 2 node end to end over
    DDS on the loopback (odometry in, command out)."""
    from ..bench.ros import bench_core
    from ..bench.ros2 import bench_ros2

    _ros2("ros2")  # rclpy is there, or the one line that says how to install it
    figures = {
        **bench_core(models, env, policy=policy, formats=("onnx",)),
        **bench_ros2(models, env, rate, seconds, policy=policy, domain=domain),
    }
    _print_figures(figures, as_json)
