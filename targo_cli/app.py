"""The `targo` command. Each command lives in its own module (cmd_*.py), which imports the library at its
top; the table below names them, so `targo --help` lists every command without loading any, and a command's
module loads only when it runs (torch, PyBullet and Open3D are seconds to import)."""

from __future__ import annotations

import importlib
import logging
import signal
import sys
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from targo import exit_codes
from targo.choices import complete
from targo.core.errors import TargoError
from targo.core.interrupts import stop_signal

# name -> (module, attribute: a typer app or a command function, the one-line help `targo --help` shows)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "run-trial": (
        "cmd_trial",
        "run_trial",
        "Run protocol trials: set up a scene at the level, capture, select "
        "the target, plan, grasp, place in the container, judge, and append one row per trial to the "
        "protocol's trials.csv.",
    ),
    "select": (
        "cmd_select",
        "select",
        "Check a target prompt on one frame: the mask, its score and the estimated occlusion.",
    ),
    "review": (
        "cmd_review",
        "review",
        "Open a trial's recording in the rerun viewer, or print the command to run when there is no display.",
    ),
    "datagen": (
        "cmd_datagen",
        "datagen",
        "Packed scenes of training objects; per target its single scene, OL, "
        "grasps labelled by executing them (single scene first, then the successes in clutter), and the "
        "shape-completion pair.",
    ),
    "benchmark": (
        "cmd_benchmark",
        "benchmark",
        "GSR per planner per 0.1 OL bin and per level with 95% intervals, each planner against the reference "
        "case by case (difference, interval, McNemar p), TARGO-Net's completion metrics, a JSON file and plots.",
    ),
    "protocol": ("cmd_protocol", "app", "Protocol progress and results from LOGS/PROTOCOL/trials.csv."),
    "drivers": ("cmd_drivers", "app", "Camera, arm and gripper drivers (built-in and plugins)."),
    "calibrate": (
        "cmd_calibrate",
        "app",
        "Hand-eye calibration of the camera (ChArUco board, every OpenCV method, best kept).",
    ),
    "dataset": ("cmd_dataset", "app", "Read TARGO / VGN datasets (setup.json, grasps.csv, scenes/, mesh_pose_dict/)."),
    "models": (
        "cmd_models",
        "app",
        "Model checkpoints (targo format; official GIGA / VGN / EdgeGraspNet state dicts load too) and the planners.",
    ),
    "train": ("cmd_train", "app", "Train the completion module or a grasp network (checkpoints in targo's format)."),
}


def load_command(name: str):
    """The click command of `name`, its module imported now; built as `app.add_typer` / `app.command` would
    (a one-command group stays a group)."""
    module, attr, _ = COMMANDS[name]
    obj = getattr(importlib.import_module(f"targo.{module}"), attr)
    holder = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
    holder.callback()(lambda: None)
    if isinstance(obj, typer.Typer):
        holder.add_typer(obj, name=name)
    else:
        holder.command(name)(obj)
    return typer.main.get_command(holder).commands[name]


class LazyGroup(TyperGroup):
    """Lists the table's commands by name and help; imports a command's module only to run it (or to show
    its own --help)."""

    def __init__(self, **attrs):
        super().__init__(**attrs)
        self.commands = {
            name: typer.core.TyperCommand(name, help=help_, callback=None) for name, (_, _, help_) in COMMANDS.items()
        }
        self._loaded: set[str] = set()

    def resolve_command(self, ctx, args):
        name = args[0] if args else None
        if name in COMMANDS and name not in self._loaded:
            self.commands[name] = load_command(name)
            self._loaded.add(name)
        return super().resolve_command(ctx, args)


app = typer.Typer(
    rich_markup_mode=None,
    name="targo",
    cls=LazyGroup,
    no_args_is_help=True,
    add_completion=True,  # --install-completion / --show-completion; option names and fixed choices complete
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import version  # 50 ms of imports that `targo --help` need not pay

        print(f"targo {version('targo')}")
        raise typer.Exit()


LOG_LEVELS = ("debug", "info", "warning", "error")


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_print_version, is_eager=True, help="Print targo's version and exit.")
    ] = False,
    log_level: Annotated[
        str,
        typer.Option(
            autocompletion=complete(LOG_LEVELS),
            help=f"Library log lines on stderr at this level and above: {', '.join(LOG_LEVELS)} (default error: "
            "a refusal stays one line; -v shows warnings and progress).",
        ),
    ] = "error",
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose",
            "-v",
            help="The same as --log-level info: drivers log connects and faults, long jobs each scene, epoch or trial.",
        ),
    ] = False,
) -> None:
    """Run a TARGO target-driven grasping cell: protocol trials, recordings and reports. With no --cell it runs
    the simulated cell (PyBullet)."""
    level = "info" if verbose and log_level == "error" else log_level.lower()
    if level not in LOG_LEVELS:
        raise TargoError(f"--log-level must be one of {', '.join(LOG_LEVELS)}, got {log_level!r}")
    logging.basicConfig(
        stream=sys.stderr,
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        force=True,
    )


def _usage_errors() -> tuple[type[Any], ...]:
    """The exception classes for bad command lines: typer >= 0.29 runs on its own copy of click."""
    classes: list[type[Any]] = []
    try:
        from typer._click.exceptions import ClickException as TyperClickException

        classes.append(TyperClickException)
    except ImportError:
        pass
    try:
        import click

        classes.append(click.ClickException)
    except ImportError:
        pass
    return tuple(classes)


def _usage_line(e) -> str:
    """click's usage block (usage, a hint, the error) as one line: the error and where the help is."""
    message = " ".join(e.format_message().split())
    ctx = getattr(e, "ctx", None)  # usage errors carry their command's context; other click errors do not
    return f"{message} (see '{ctx.command_path} --help')" if ctx is not None else message


def _caused_by_interrupt(e: BaseException) -> bool:
    seen = set()
    cause: BaseException | None = e
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Entry point: user errors become one line on stderr and a non-zero exit, never a traceback."""
    # pymodbus logs every failed connection attempt itself; the driver's error already says it in one line
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    aborts: tuple[type[BaseException], ...] = (typer.Abort, KeyboardInterrupt)
    try:
        import click

        aborts += (click.exceptions.Abort,)
    except ImportError:
        pass
    try:
        rv = app(args=argv, prog_name="targo", standalone_mode=False)
        code = rv if isinstance(rv, int) else 0
        if code == exit_codes.INTERRUPTED:  # typer hands Ctrl-C back as exit code 130
            print("targo: interrupted", file=sys.stderr)
    except TargoError as e:
        print(f"targo: error: {e}", file=sys.stderr)
        code = exit_codes.exit_code_for(e)
    except typer.Exit as e:
        code = e.exit_code
    except _usage_errors() as e:
        if e.format_message():  # a group run bare has printed its help and says nothing more
            print(f"targo: error: {_usage_line(e)}", file=sys.stderr)
        code = e.exit_code
    except aborts:
        print("targo: interrupted", file=sys.stderr)
        code = exit_codes.INTERRUPTED
    except Exception as e:
        if not _caused_by_interrupt(e):
            raise
        print("targo: interrupted", file=sys.stderr)  # Ctrl-C inside a library call that wrapped it
        code = exit_codes.INTERRUPTED
    if code == exit_codes.INTERRUPTED:  # interrupted: a late second delivery must not turn the exit into a crash
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if stop_signal() == signal.SIGTERM:  # the convention: 128 + the signal's number
            code = exit_codes.TERMINATED
    if argv is None:
        sys.exit(code)
    return code
