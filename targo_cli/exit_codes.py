"""The CLI's exit codes: one table from error classes (and command outcomes) to the code `targo` exits with.

The library raises typed errors and knows nothing of exit codes; only the CLI maps them, here.
"""

from __future__ import annotations

from targo.core.errors import (
    ClusterError,
    DriverError,
    NotReadyError,
    RowNotWritten,
    SafetyLimitError,
    TargoError,
    UnreachableError,
)

OK = 0
QUIT = 1  # the operator quit at a prompt
BAD_INPUT = 2  # a config, command-line value, name or file that cannot be used; nothing was done
DEVICE = 3  # a device failed or the arm cannot reach a pose; a trial ended aborted (not by the operator's stop) or its row could not be
# written; a driver check failed;
# cluster tasks failed after their retries
LIMIT = 4  # a motion command outside the motion limits (nothing sent); a calibration check that failed
NOT_READY = 5  # a real cell that must not move (no usable calibration)
INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)
TERMINATED = 143  # SIGTERM during run-trial (128 + SIGTERM): the arm stopped, the trial recorded aborted

# Most specific first: the first class the error is an instance of gives the code.
ERROR_CODES: tuple[tuple[type[TargoError], int], ...] = (
    (NotReadyError, NOT_READY),
    (SafetyLimitError, LIMIT),
    (DriverError, DEVICE),
    (RowNotWritten, DEVICE),  # a trial ran and ended badly: never "nothing was done"
    (ClusterError, DEVICE),
    (UnreachableError, DEVICE),
    (TargoError, BAD_INPUT),
)


# What each code means, for the manual's table (`tests/repository/test_docs.py` keeps the two equal).
CODE_DOCS: tuple[tuple[int, str], ...] = (
    (OK, "done"),
    (QUIT, "the operator quit at a prompt (`targo select`)"),
    (
        BAD_INPUT,
        "bad input: a config, command-line value, name or file that cannot be used (`TargoError`); nothing was done",
    ),
    (
        DEVICE,
        "a device failed or the arm cannot reach a pose (`DriverError`, `UnreachableError`; any exception "
        "out of a driver or plugin is one, naming the driver and the call); a trial ended aborted (not by the operator's stop at go / stop); a trial's "
        "recording or row could not be written (`RowNotWritten`: the line says the trial's outcome); `drivers check` "
        "found a failure; a Ray cluster did not answer or its tasks failed after their retries (`ClusterError`)",
    ),
    (
        LIMIT,
        "a motion command outside the motion limits, nothing sent (`SafetyLimitError`); `calibrate --check` failed",
    ),
    (NOT_READY, "a real cell that must not move: no usable calibration (`NotReadyError`)"),
    (INTERRUPTED, "interrupted (Ctrl-C); every finished trial, scene or epoch is kept"),
    (
        TERMINATED,
        "`run-trial` stopped by SIGTERM (128 + 15): the arm stopped, the trial in progress recorded as "
        "aborted, every earlier one kept (other commands end as SIGTERM ends any process)",
    ),
)


def codes_markdown() -> str:
    """The manual's table of exit codes."""
    return "\n".join(["| code | when |", "|---|---|"] + [f"| {c} | {d} |" for c, d in CODE_DOCS]) + "\n"


def exit_code_for(error: TargoError) -> int:
    """The exit code of a typed error."""
    for cls, code in ERROR_CODES:
        if isinstance(error, cls):
            return code
    return BAD_INPUT
