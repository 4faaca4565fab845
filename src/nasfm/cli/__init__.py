"""The ``nasfm`` command: a thin layer over the library; each sub-command has its own module."""

from __future__ import annotations

import sys

import typer

from . import bench as _bench
from . import deploy as _deploy
from . import env as _env
from . import learn as _learn
from . import people as _people
from . import tables as _tables
from . import tune as _tune
from .evaluate import evaluate
from .record import record
from .replay import replay
from .reproduce import reproduce
from .sim import simulate
from .teleop import teleop

app = typer.Typer(
    name="nasfm",
    help="Neural Aerial Social Force Model: teach a drone to accompany a walking person.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(_env.app, name="env")
app.add_typer(_bench.app, name="bench")
app.add_typer(_learn.dataset_app, name="dataset")
app.add_typer(_learn.learn_app, name="learn")
app.add_typer(_tables.app, name="tables")
app.add_typer(_tune.app, name="tune")
app.add_typer(_deploy.export_app, name="export")
app.add_typer(_deploy.import_app, name="import")
app.add_typer(_deploy.ros_app, name="ros")
app.add_typer(_deploy.ros2_app, name="ros2")
app.add_typer(_people.app, name="people")
app.command("train")(_learn.train)
app.command("simulate")(simulate)
app.command("record")(record)
app.command("replay")(replay)
app.command("evaluate")(evaluate)
app.command("reproduce")(reproduce)
app.command("teleop")(teleop)


#: The optional parts of the install: a module missing at run time -> the extra that brings it.
EXTRAS = {"torch": "learn", "sklearn": "learn", "onnxruntime": "deploy", "onnx": "learn",
          "rosbags": "bag", "pygame": "teleop", "optuna": "tune", "ray": "ray"}  # fmt: skip


def main() -> None:
    """The ``nasfm`` script: :data:`app`, with a missing optional part said in one line."""
    try:
        app()
    except ModuleNotFoundError as exc:
        top = (exc.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        sys.stderr.write(
            f"error: this command needs {top}, which this install lacks: "
            f"pip install 'nasfm[{EXTRAS[top]}]'\n"
        )
        sys.exit(1)
