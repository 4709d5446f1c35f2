"""Typed errors a user can cause. The CLI prints their message on one line and exits non-zero."""


class TargoError(Exception):
    """Base for every error that is the user's or the cell's, not a bug. The CLI maps each class to its exit
    code (targo_cli/exit_codes.py)."""


class ConfigError(TargoError):
    """The cell config (or a command-line value) is missing, malformed or of the wrong type."""


class UnknownNameError(TargoError):
    """A level, planner, driver or object name that is not known; the message lists the known ones."""

    def __init__(self, kind: str, name: str, known: list[str] | tuple[str, ...]):
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(sorted(known)) or '(none)'}")
        self.name = name
        self.known = list(known)


class DriverError(TargoError):
    """A device could not connect, timed out or reported a fault."""


class CameraTimeout(DriverError):
    """No frame within the camera's timeout, or a frame dropped on the way."""


class GripperFault(DriverError):
    """The gripper reported a fault; `code` holds the device's own fault code when there is one."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code


class ConnectionLost(DriverError):
    """A device stopped answering on its link (a Modbus peer, an RTDE socket)."""


class ProtectiveStop(DriverError):
    """The arm's controller stopped it (protective or emergency stop); a person must clear it."""


class UnreachableError(TargoError):
    """The arm cannot reach a pose within its joint limits."""


class SafetyLimitError(TargoError):
    """A motion command outside the cell's motion limits; nothing was sent."""


class NotReadyError(TargoError):
    """A real cell that must not move: no usable calibration."""


class StorageError(TargoError):
    """The logs directory (or another output) cannot be written or read."""


class RowNotWritten(TargoError):
    """A trial ran (the arm may have moved) but its row could not be written: the message holds the outcome,
    so the operator still learns it."""


class NoGraspError(TargoError):
    """The planner found no grasp; the trial is recorded as a failure with reason "no grasp"."""


class ClusterError(TargoError):
    """Ray is missing, the cluster cannot be reached, or tasks failed after their retries."""


class PlannerError(TargoError):
    """A planner (built-in or a plugin) raised, or returned something that is not a Plan: the trial is aborted
    with this one line, a benchmark records the case as a planner error and goes on."""


class StoppedByOperator(TargoError):
    """The operator said stop at the go / stop step: nothing moved towards the grasp."""
