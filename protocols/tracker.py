"""The protocol tracker: `logs/<protocol>/trials.csv`, one row per trial.

Rows are appended whole and fsynced, under an exclusive lock, so a crash loses at most the trial in progress
and never an earlier row. A row never holds a raw newline (they are written as spaces), so every newline
outside quotes ends a record; a torn last record (a kill during the write itself) is cut off on the next
open, at the last newline outside quotes, and the protocol resumes with the next trial id. A last record
that is whole but for its newline (an editor's or a script's doing) is completed, never cut: a row once
written is never lost, and its trial id never handed out again. A write that
cannot complete (a full disk) is undone and reported in one line. Readers validate: the header, each row's
outcome and id, UTF-8.
"""

from __future__ import annotations

import csv
import fcntl
import glob
import io
import json
import math
import os
import typing
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from targo.core.errors import StorageError
from targo.core.storage import check_regular_file, check_writable

SCHEMA = 4  # 2 added occlusion_estimate and level_flag; 3 added checkpoint; 4 added gripper_object


def _column(doc: str, default: Any = "") -> Any:
    """A TrialRow field: its default and what the column holds (the manual's table)."""
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(), metadata={"doc": doc})
    return field(default=default, metadata={"doc": doc})


@dataclass
class TrialRow:
    """One trial as trials.csv holds it: the fields are the columns, in order (then `schema`). A trial fills
    it stage by stage; what it never reaches stays empty (None, or "" for text), an empty cell in the CSV."""

    trial_id: str = _column(
        "`<protocol>-NNNN`, never handed out twice (not even when a row was lost but its recording exists)"
    )
    started_at: str = _column("ISO 8601 time the trial started, UTC")
    cell: str = _column("the cell's name (`[cell] name`)")
    planner: str = _column(
        "targo-net, targo-net-no-sc, giga, giga-hr, vgn, edge-grasp, vn-edge-grasp, antipodal or a plugin's name"
    )
    level: str = _column("easy, medium or hard (the level asked for)")
    occlusion_level: float | None = _column("the trial's OL: exact in the sim, the estimate on a real cell", None)
    n_objects: int | None = _column("objects in the scene", None)
    objects: list = _column("their names, a JSON list", [])
    target: str = _column("the target's name")
    outcome: str = _column("success, failure, aborted (dry-run rows live in `<protocol>-dry-run`)", "aborted")
    failure_reason: str = _column(
        "no grasp, unreachable, empty grasp, dropped, grasped another object, wrong object, or the error that "
        "aborted the trial and its stage"
    )
    grasp_pose: list[float] | None = _column("the executed grasp, `[x, y, z, qx, qy, qz, qw]` in the task frame", None)
    grasp_width: float | None = _column("the planned opening, m", None)
    stage_timings: dict = _column("JSON: seconds per stage", {})
    seed: int | None = _column("the trial's seed: `--seed <it> --trials 1` runs it again", None)
    recording: str = _column("the `.rrd`, relative to the protocol folder, or `missing: <why>`")
    occlusion_source: str = _column("sim-exact, or estimate on a real cell")
    mask_iou: float | None = _column("sim only: the target mask against the true visible mask", None)
    calibration: str = _column("where the camera pose came from: the calibration file, or sim ground truth")
    occlusion_estimate: float | None = _column("the camera-only estimate, every trial", None)
    level_flag: str = _column("accepted-mismatch when the operator accepted an estimate outside the level")
    checkpoint: dict | None = _column(
        'JSON `{"path", "weights_sha256", "file_sha256"}` of the planner\'s weights (schema 3 and 4 files before '
        'these names: `{"path", "sha256"}`, the weights\' hash); empty for the analytic planner',
        None,
    )
    gripper_object: str = _column(
        "the gripper's own object detection after the close (yes, no; empty where it did not close)"
    )

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_record(cls, record: dict[str, str]) -> TrialRow:
        """A row read back from its CSV record (text per column; an older file lacks the later columns, which
        keep their defaults): ValueError naming the column whose text is not of its type."""
        hints = typing.get_type_hints(cls)
        values: dict[str, Any] = {}
        for f in fields(cls):
            text = record.get(f.name, "")
            read = _READ.get(hints[f.name])
            if read is None:
                values[f.name] = text
            elif text != "":
                try:
                    values[f.name] = read(text)
                except (ValueError, TypeError):
                    raise ValueError(f"column {f.name}: {text[:40]!r} is not {read.__doc__}") from None
        return cls(**values)


def _json_of(kind: type) -> Callable[[str], Any]:
    def read(text: str) -> Any:
        value = json.loads(text)
        if not isinstance(value, kind):
            raise ValueError(text)
        return value

    read.__doc__ = f"a JSON {kind.__name__}"
    return read


def _number(kind: type) -> Callable[[str], Any]:
    def read(text: str) -> Any:
        value = kind(text)
        if not math.isfinite(value):
            raise ValueError(text)
        return value

    read.__doc__ = "an integer" if kind is int else "a finite number"
    return read


# how a typed column's text reads back (text columns stay text)
_READ: dict[Any, Callable[[str], Any]] = {
    float | None: _number(float),
    int | None: _number(int),
    list: _json_of(list),
    list[float] | None: _json_of(list),
    dict: _json_of(dict),
    dict | None: _json_of(dict),
}


SCHEMA_DOC = f"{SCHEMA}; a schema-2 or -3 file gains the later columns (empty) in place, schema 1 is refused"
COLUMN_DOCS: tuple[tuple[str, str], ...] = tuple((f.name, f.metadata["doc"]) for f in fields(TrialRow)) + (
    ("schema", SCHEMA_DOC),
)
COLUMNS = tuple(name for name, _ in COLUMN_DOCS)
COLUMNS_V3 = tuple(c for c in COLUMNS if c != "gripper_object")  # schema 3: without gripper_object
COLUMNS_V2 = tuple(c for c in COLUMNS_V3 if c != "checkpoint")  # schema 2: without checkpoint too
OLDER = (list(COLUMNS_V2), list(COLUMNS_V3))  # headers a file is upgraded from in place


def columns_markdown() -> str:
    """The manual's table of the trials file's columns."""
    lines = ["| column | what |", "|---|---|"]
    lines += [f"| `{name}` | {doc} |" for name, doc in COLUMN_DOCS]
    return "\n".join(lines) + "\n"


OUTCOMES = ("success", "failure", "aborted", "dry-run")  # dry-run rows live in <protocol>-dry-run, never judged


@dataclass
class Tracker:
    """Append-only CSV of one protocol's trials."""

    directory: Path

    @property
    def path(self) -> Path:
        return self.directory / "trials.csv"

    def open(self) -> Tracker:
        check_regular_file(self.path, "the trials file")
        check_writable(self.directory)
        self._repair()
        return self

    def _repair(self) -> None:
        """Under the lock: cut a torn final record left by a process killed mid-write; write the header on a
        new (or emptied) file, once however many processes open it at the same time."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            with os.fdopen(os.dup(fd), "rb") as f:
                data = f.read()
            end = last_record_end(data)
            if end != len(data) and complete_record(data, end):
                _write_all(fd, b"\n", self.path)  # a whole last row that only lost its newline: kept
                data += b"\n"
            elif end != len(data):
                os.ftruncate(fd, end)
                os.fsync(fd)
                data = data[:end]
            if not data:
                _write_all(fd, (",".join(COLUMNS) + "\n").encode(), self.path)
                return
        finally:
            os.close(fd)
        try:
            header = data.split(b"\n", 1)[0].decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            raise StorageError(f"{self.path} is not a targo trials file (not UTF-8 text)") from None
        if header.split(",") in OLDER:
            self._upgrade()
        elif header.split(",") != list(COLUMNS):
            raise StorageError(f"{self.path} is not a targo trials file of schema {SCHEMA} (header differs)")

    def _upgrade(self) -> None:
        """A schema-2 or -3 file gains the later columns, empty, rewritten whole under the lock and renamed
        into place (its rows keep their schema: they hold no such values)."""
        with open(self.path, "r+", newline="") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            rows = list(csv.DictReader(f))
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows({**{c: "" for c in COLUMNS}, **r} for r in rows)
            tmp = self.path.with_name(self.path.name + ".upgrade")
            tmp.write_text(buf.getvalue())
            with open(tmp, "rb") as t:
                os.fsync(t.fileno())
            os.replace(tmp, self.path)

    def _write_raw(self, text: str) -> None:
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            _write_all(fd, text.encode(), self.path)
        finally:
            os.close(fd)

    def rows(self) -> list[TrialRow]:
        """Every complete row, validated: the header of this schema (or 2), an outcome of OUTCOMES and a
        trial id in each; a torn last record is not a row. Anything else is one StorageError."""
        if not self.path.exists():
            return []
        check_regular_file(self.path, "the trials file")  # a FIFO would block the read forever
        data = self.path.read_bytes()
        end = last_record_end(data)
        data = data + b"\n" if end != len(data) and complete_record(data, end) else data[:end]
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise StorageError(f"{self.path} is not a targo trials file (not UTF-8 text)") from None
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if reader.fieldnames is None:
            return []
        if list(reader.fieldnames) not in (list(COLUMNS), *OLDER):
            raise StorageError(f"{self.path} is not a targo trials file of schema {SCHEMA} (header differs)")
        rows = []
        for i, r in enumerate(reader, start=2):
            if None in r or any(v is None for v in r.values()):
                n = sum(v is not None for k, v in r.items() if k is not None) + len(r.get(None, []))
                raise StorageError(f"{self.path} line {i}: a row of {n} fields, not {len(reader.fieldnames)}")
            if r["outcome"] not in OUTCOMES:
                raise StorageError(
                    f"{self.path} line {i}: outcome {r['outcome']!r} is not one of {', '.join(OUTCOMES)}"
                )
            if not r["trial_id"] or not r["trial_id"].rsplit("-", 1)[-1].isdigit():
                raise StorageError(f"{self.path} line {i}: trial id {r['trial_id']!r} is not <protocol>-<number>")
            try:
                rows.append(TrialRow.from_record(r))  # an older file's rows: the later columns empty
            except ValueError as e:
                raise StorageError(f"{self.path} line {i}: {e}") from None
        return rows

    def next_trial_id(self, prefix: str, recordings: Path | None = None) -> str:
        """The id after every row's and every recording's in `recordings` (`<prefix>-NNNN.rrd`): an id is
        never handed out twice, and a recording never overwritten, even where a row was lost by hand."""
        n = 0
        for r in self.rows():
            tail = r.trial_id.rsplit("-", 1)[-1]
            if tail.isdigit():
                n = max(n, int(tail))
        if recordings is not None and recordings.is_dir():
            for f in recordings.glob(f"{glob.escape(prefix)}-*.rrd*"):
                tail = f.name[len(prefix) + 1 :].split(".", 1)[0]
                if tail.isdigit():
                    n = max(n, int(tail))
        return f"{prefix}-{n + 1:04d}"

    def append(self, row: TrialRow) -> None:
        """Write one row in a single write, then fsync."""
        if not row.trial_id:
            raise ValueError("a row needs its trial_id")
        if row.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}")
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writerow({**{k: _cell(v) for k, v in row.to_dict().items()}, "schema": SCHEMA})
        self._write_raw(buf.getvalue())


def _cell(v) -> str:
    """A field's text: empty for None, JSON for containers (newlines escaped), and no raw newline in any
    text."""
    if v is None:
        return ""
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, separators=(",", ":"))
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v).replace("\r\n", " ").replace("\n", " ").replace("\r", " ")


def last_record_end(data: bytes) -> int:
    """The length of `data` up to its last complete CSV record: the last newline outside quotes (an even
    number of quote characters before it; doubled quotes inside a field keep the count even)."""
    quotes, pos, end = 0, 0, 0
    for line in data.split(b"\n")[:-1]:
        quotes += line.count(b'"')
        pos += len(line) + 1
        if quotes % 2 == 0:
            end = pos
    return end


def complete_record(data: bytes, end: int) -> bool:
    """Whether the text after the last complete record (`data[end:]`, no newline after it) is itself a whole
    row that only lost its newline: the header, or a row of the header's width whose outcome and trial id
    read and whose last field (the schema) is a number. A write torn earlier fails one of these."""
    tail = data[end:]
    if tail.count(b'"') % 2:  # a quoted field still open: torn
        return False
    try:
        fields = next(csv.reader(io.StringIO(tail.decode("utf-8"), newline="")))
        header = next(csv.reader([data[: data.index(b"\n")].decode("utf-8")])) if end else None
    except (UnicodeDecodeError, csv.Error, StopIteration, ValueError):
        return False
    if end == 0:  # the header itself
        return fields in (list(COLUMNS), *OLDER)
    if header is None or len(fields) != len(header):
        return False
    row = dict(zip(header, fields))
    return (
        row.get("outcome") in OUTCOMES
        and row.get("trial_id", "").rsplit("-", 1)[-1].isdigit()
        and row.get("schema", "").isdigit()
    )


def _write_all(fd: int, data: bytes, path: Path) -> None:
    """Write all of `data` at the end of `fd` and fsync; a write that cannot complete (short writes that stop,
    a full disk) is cut back off, so the file is as it was, and reported in one line."""
    start = os.lseek(fd, 0, os.SEEK_END)
    done = 0
    try:
        while done < len(data):
            n = os.write(fd, data[done:])
            if n <= 0:
                raise OSError(28, "no space left on device")
            done += n
        os.fsync(fd)
    except OSError as e:
        try:
            os.ftruncate(fd, start)
            os.fsync(fd)
        except OSError:
            pass
        raise StorageError(f"could not write {path}: {e.strerror or e}; the file is as it was before") from None
