"""Running a protocol: trial ids, seeds, the tracker and the recordings folder around `run_trial`."""

from __future__ import annotations

import fcntl
import logging
import secrets
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from targo.core.errors import ConfigError, RowNotWritten, StorageError
from targo.core.interrupts import check_stop, clear_stop
from targo.core.storage import check_folder, check_regular_file, check_writable
from targo.protocols.tracker import Tracker, TrialRow
from targo.protocols.trial import TrialOptions, TrialResult, run_trial

log = logging.getLogger(__name__)

PROTOCOL_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


def protocol_dir(logs: Path, protocol: str) -> Path:
    if not protocol or not set(protocol) <= PROTOCOL_NAME_CHARS or protocol.startswith("."):
        raise ConfigError(f"protocol name {protocol!r} may hold only letters, digits, '-', '_' and '.'")
    return Path(logs) / protocol


@dataclass
class ProtocolRun:
    logs: Path
    protocol: str

    @property
    def directory(self) -> Path:
        return protocol_dir(self.logs, self.protocol)

    def tracker(self) -> Tracker:
        return Tracker(self.directory)

    def recordings(self) -> Path:
        return self.directory / "recordings"


def judged_seeds(rows: list[TrialRow], level: str | None, planner: str) -> set[int]:
    """Seeds of the sim trials of `level` and `planner` already judged (success or failure) in `rows`: a sim
    scene depends on its seed alone, so running one again is the same evidence twice."""
    return {
        r.seed
        for r in rows
        if r.outcome in ("success", "failure")
        and r.level == (level or "")
        and r.planner == planner
        and r.occlusion_source.startswith("sim")
        and r.seed is not None
    }


def run_trials(
    cell,
    operator,
    planner,
    segmenter,
    opts: TrialOptions,
    *,
    logs: Path,
    protocol: str,
    trials: int,
    seed: int | None = None,
    repeat: bool = False,
    on_skip: Callable[[int], None] | None = None,
) -> Iterator[TrialResult]:
    """Run `trials` trials, appending each finished row before the next starts.

    Trial k of this call uses seed `seed + k` (a random base seed when None), written in its row, so any
    one trial can be re-run alone with `--seed <its seed> --trials 1`. In the sim, a seed whose trial of the
    same level and planner is already judged in the protocol is skipped (`on_skip(seed)`), not counted
    twice, unless `repeat`.
    """
    run = ProtocolRun(Path(logs), protocol)
    tracker = _open_protocol(run, opts.record)
    base = secrets.randbelow(2**31) if seed is None else int(seed)
    clear_stop()
    need = opts.min_free_mb if opts.record else min(opts.min_free_mb, 1.0)
    with _exclusive(run.directory / ".lock", protocol):
        _remove_unfinished_recordings(run)
        done = (
            set()
            if repeat or cell.sim is None
            else judged_seeds(tracker.rows(), opts.level, opts.planner or planner.name)
        )
        for k in range(trials):
            check_stop()
            if base + k in done:
                if on_skip:
                    on_skip(base + k)
                continue
            trial_id = tracker.next_trial_id(run.protocol, run.recordings())
            check_free_space(run.directory, need)  # before anything moves
            result = run_trial(
                cell,
                operator,
                planner,
                segmenter,
                opts,
                trial_id=trial_id,
                seed=base + k,
                recording_path=run.recordings() / f"{trial_id}.rrd",
                protocol_dir=run.directory,
            )
            _write_row(tracker, result)
            if result.error is not None:
                raise result.error
            yield result
            if result.fault:  # a device fault: no further trial on this cell until a person has looked
                break


def _open_protocol(run: ProtocolRun, record: bool) -> Tracker:
    """The protocol's tracker, everything in its folder checked before anything is made in it."""
    check_regular_file(run.directory / "trials.csv", "the trials file")
    check_regular_file(run.directory / ".lock", "the protocol's lock file")
    check_folder(run.recordings(), "the recordings folder")
    tracker = run.tracker().open()
    check_writable(run.recordings(), keep=record)  # --no-record: no recordings/ folder either
    return tracker


def _remove_unfinished_recordings(run: ProtocolRun) -> None:
    """A run killed mid-trial left that trial's unfinished recording (its row was never written); the lock
    says no other run is writing one now."""
    for stale in sorted(run.recordings().glob("*.rrd.partial")):
        log.warning("removing %s: the recording of a trial a killed run did not finish", stale)
        stale.unlink(missing_ok=True)


def _write_row(tracker: Tracker, result: TrialResult) -> None:
    """The trial's row appended; a row that cannot be written says how the trial ended (the arm may have
    moved) and that its row is lost."""
    try:
        tracker.append(result.row)
    except StorageError as e:
        r = result.row
        why = f" ({r.failure_reason})" if r.failure_reason else ""
        raise RowNotWritten(
            f"trial {r.trial_id} ended {r.outcome}{why}, but its row could not be written: {e}"
        ) from None


def check_free_space(directory: Path, need_mb: float) -> None:
    """Refuse (one line) when the protocol folder's file system has less than `need_mb` free: a trial must
    not move the arm and then find no room for its recording and row."""
    free = shutil.disk_usage(directory).free / 1e6
    if free < need_mb:
        raise StorageError(
            f"{directory} has {free:.1f} MB free, less than the {need_mb:g} MB a trial's recording and row need "
            "(--min-free-mb): nothing moved"
        )


@contextmanager
def _exclusive(lock_path: Path, protocol: str):
    """One run per protocol at a time: trial ids are handed out from the rows already written."""

    with open(lock_path, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StorageError(f"protocol {protocol!r} is in use by another run (lock {lock_path})") from None
        yield
