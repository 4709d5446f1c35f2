"""The `targo` command. Each command group lives in its own module; heavy libraries load inside the
commands, so `targo --help` stays fast."""

from __future__ import annotations

import sys

import typer

from targo import (
    cmd_benchmark,
    cmd_calibrate,
    cmd_datagen,
    cmd_dataset,
    cmd_drivers,
    cmd_models,
    cmd_protocol,
    cmd_review,
    cmd_select,
    cmd_train,
    cmd_trial,
)

app = typer.Typer(
    name="targo",
    help="Run a TARGO target-driven grasping cell: protocol trials, recordings and reports. "
    "With no --cell it runs the simulated cell (PyBullet).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("run-trial")(cmd_trial.run_trial)
app.command("select")(cmd_select.select)
app.command("review")(cmd_review.review)
app.add_typer(cmd_protocol.app, name="protocol")
app.add_typer(cmd_drivers.app, name="drivers")
app.add_typer(cmd_calibrate.app, name="calibrate")
app.add_typer(cmd_dataset.app, name="dataset")
app.command("datagen")(cmd_datagen.datagen)
app.command("benchmark")(cmd_benchmark.benchmark)
app.add_typer(cmd_models.app, name="models")
app.add_typer(cmd_train.app, name="train")


def _usage_errors() -> tuple[type, ...]:
    """The exception classes for bad command lines: typer >= 0.29 runs on its own copy of click."""
    classes = []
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


def _caused_by_interrupt(e: BaseException) -> bool:
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Entry point: user errors become one line on stderr and a non-zero exit, never a traceback."""
    import logging

    from targo.errors import TargoError

    # pymodbus logs every failed connection attempt itself; the driver's error already says it in one line
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    aborts = (typer.Abort, KeyboardInterrupt)
    try:
        import click

        aborts += (click.exceptions.Abort,)
    except ImportError:
        pass
    try:
        rv = app(args=argv, prog_name="targo", standalone_mode=False)
        code = rv if isinstance(rv, int) else 0
        if code == 130:  # typer hands Ctrl-C back as exit code 130
            print("targo: interrupted", file=sys.stderr)
    except TargoError as e:
        print(f"targo: error: {e}", file=sys.stderr)
        code = e.exit_code
    except typer.Exit as e:
        code = e.exit_code
    except _usage_errors() as e:
        e.show()
        code = e.exit_code
    except aborts:
        print("targo: interrupted", file=sys.stderr)
        code = 130
    except Exception as e:
        if not _caused_by_interrupt(e):
            raise
        print("targo: interrupted", file=sys.stderr)  # Ctrl-C inside a library call that wrapped it
        code = 130
    if code == 130:  # interrupted: a late second delivery must not turn the exit into a crash
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if argv is None:
        sys.exit(code)
    return code
