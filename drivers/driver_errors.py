"""Every driver failure a driver failure: an exception of any kind out of a driver (a plugin's bug, a
decoder's IndexError, a constructor's ValueError) becomes a DriverError naming the device, its type, the call
and the cause, so the trial ends as an aborted row with exit 3 instead of a traceback."""

from __future__ import annotations

import functools

from targo.core.errors import DriverError, TargoError

# the interface calls of each kind (targo.drivers.base), the ones wrapped on a built driver
CALLS = {
    "camera": ("connect", "disconnect", "capture"),
    "arm": (
        "connect",
        "disconnect",
        "tcp_pose",
        "joint_positions",
        "reachable",
        "move_linear",
        "move_joint",
        "move_joint_to",
        "home",
        "stop",
        "forward_kinematics",
        "set_tool",
        "why_unreachable",
        "home_pose",
        "check_motions",
    ),
    "gripper": ("connect", "disconnect", "activate", "open", "grasp", "width"),
}


def driver_failure(kind: str, type_name: str, call: str, e: BaseException) -> DriverError:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return DriverError(f"{kind} driver {type_name!r} ({call}): {type(e).__name__}{': ' + text if text else ''}")


def _wrap(method, kind: str, type_name: str, call: str):
    @functools.wraps(method)
    def guarded(*args, **kwargs):
        try:
            return method(*args, **kwargs)
        except TargoError:
            raise
        except Exception as e:  # not KeyboardInterrupt or SystemExit: an interrupt stays one
            raise driver_failure(kind, type_name, call, e) from e

    return guarded


def guard(device, kind: str, type_name: str):
    """`device` with each interface call of its kind wrapped (on the instance; the object stays itself)."""
    for call in CALLS[kind]:
        method = getattr(device, call, None)
        if callable(method):
            setattr(device, call, _wrap(method, kind, type_name, call))
    return device
