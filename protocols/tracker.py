"""The protocol tracker: `logs/<protocol>/trials.csv`, one row per trial.

Rows are appended whole and fsynced, under an exclusive lock, so a crash loses at most the trial in progress
and never an earlier row. A torn last line (a kill during the write itself) is cut off on the next open, and
the protocol resumes with the next trial id.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

from targo.errors import StorageError

SCHEMA = 3  # 2 added occlusion_estimate and level_flag; 3 added checkpoint
COLUMNS_V2 = (
    "trial_id", "started_at", "cell", "planner", "level", "occlusion_level", "n_objects", "objects", "target",
    "outcome", "failure_reason", "grasp_pose", "grasp_width", "stage_timings", "seed", "recording",
    "occlusion_source", "mask_iou", "calibration", "occlusion_estimate", "level_flag", "schema",
)
# checkpoint: {"path", "sha256"} of the planner's weights (empty for the analytic planner)
COLUMNS = COLUMNS_V2[:-1] + ("checkpoint", "schema")
OUTCOMES = ("success", "failure", "aborted", "dry-run")  # dry-run rows live in <protocol>-dry-run, never judged


def check_writable(directory: Path) -> None:
    """Fail early, with one line, if the logs directory cannot be made or written."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise StorageError(f"logs directory {str(directory)!r} is not writable: {e.strerror or e}") from None


@dataclass
class Tracker:
    """Append-only CSV of one protocol's trials."""

    directory: Path

    @property
    def path(self) -> Path:
        return self.directory / "trials.csv"

    def open(self) -> "Tracker":
        check_writable(self.directory)
        self._repair()
        return self

    def _repair(self) -> None:
        """Cut a torn final line left by a process killed mid-write; write the header on a new file."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            self._write_raw(",".join(COLUMNS) + "\n")
            return
        with open(self.path, "rb+") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            data = f.read()
            if not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)
                os.fsync(f.fileno())
        header = data.split(b"\n", 1)[0].decode()
        if header.split(",") == list(COLUMNS_V2):
            self._upgrade_v2()
        elif header.split(",") != list(COLUMNS):
            raise StorageError(f"{self.path} is not a targo trials file of schema {SCHEMA} (header differs)")

    def _upgrade_v2(self) -> None:
        """A schema-2 file gains the empty checkpoint column, rewritten whole under the lock and renamed into
        place (its rows keep schema 2: they name no checkpoint)."""
        with open(self.path, "r+", newline="") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            rows = list(csv.DictReader(f))
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows({**r, "checkpoint": ""} for r in rows)
            tmp = self.path.with_name(self.path.name + ".upgrade")
            tmp.write_text(buf.getvalue())
            with open(tmp, "rb") as t:
                os.fsync(t.fileno())
            os.replace(tmp, self.path)

    def _write_raw(self, text: str) -> None:
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.write(fd, text.encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def rows(self) -> list[dict]:
        if not self.path.exists():
            return []
        with open(self.path, newline="") as f:
            text = f.read()
        if not text.endswith("\n"):  # a torn last line is not a row
            text = text[: text.rfind("\n") + 1]
        return list(csv.DictReader(io.StringIO(text)))

    def next_trial_id(self, prefix: str) -> str:
        n = 0
        for r in self.rows():
            tail = r["trial_id"].rsplit("-", 1)[-1]
            if tail.isdigit():
                n = max(n, int(tail))
        return f"{prefix}-{n + 1:04d}"

    def append(self, row: dict) -> None:
        """Write one complete row (all columns) in a single write, then fsync."""
        missing = set(COLUMNS) - set(row) - {"schema", "checkpoint"}
        if missing:
            raise ValueError(f"row lacks {sorted(missing)}")
        if row["outcome"] not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}")
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writerow({**{k: _cell(row.get(k, "")) for k in COLUMNS}, "schema": SCHEMA})
        self._write_raw(buf.getvalue())


def _cell(v) -> str:
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, separators=(",", ":"))
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v)
