"""`targo review TRIAL_ID`: open a trial's recording in the rerun viewer."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Annotated

import typer

from targo.core.errors import StorageError
from targo.protocols.protocol import protocol_dir
from targo.protocols.tracker import Tracker


def find_recording(logs: Path, trial_id: str, protocol: str | None) -> Path:
    """The .rrd of a trial, looked up in the trials CSV of `protocol` (or of every protocol under logs)."""

    dirs = (
        [protocol_dir(logs, protocol)] if protocol else sorted(p for p in logs.glob("*") if (p / "trials.csv").exists())
    )
    for d in dirs:
        for row in Tracker(d).rows():
            if row.trial_id == trial_id:
                if not row.recording or row.recording.startswith("missing"):
                    why = f" ({row.recording})" if row.recording else ""
                    raise StorageError(f"trial {trial_id} has no recording{why}")
                path = d / row.recording
                if not path.resolve().is_relative_to(d.resolve()):
                    raise StorageError(
                        f"the recording of {trial_id} ({row.recording!r}) is outside its protocol's folder {d}: refused"
                    )
                if not path.exists():
                    raise StorageError(f"recording of {trial_id} is missing: {path}")
                return path
    where = f"protocol {protocol!r}" if protocol else f"any protocol under {logs}"
    raise StorageError(f"no trial {trial_id!r} in {where}")


def rerun_executable() -> str:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else (shutil.which("rerun") or "rerun")


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def review(
    trial_id: Annotated[str, typer.Argument(help="Trial id, e.g. default-0003.")],
    protocol: Annotated[str | None, typer.Option(help="Protocol name (default: search every protocol).")] = None,
    logs: Annotated[Path, typer.Option(help="Logs directory.")] = Path("logs"),
    print_only: Annotated[bool, typer.Option("--print", help="Only print the command that opens it.")] = False,
) -> None:
    """Open a trial's recording in the rerun viewer, or print the command to run when there is no display."""
    path = find_recording(logs, trial_id, protocol)
    cmd = [rerun_executable(), str(path)]
    if print_only or not has_display():
        line = shlex.join(cmd)  # a path with spaces stays one argument
        print(f"no display here; open the recording with:\n  {line}" if not print_only else line)
        return
    subprocess.Popen(cmd, start_new_session=True)
    print(f"opened {path} in the rerun viewer")
