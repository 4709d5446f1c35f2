"""A protocol of trials (targo.protocols.protocol): the paper's whole protocol runs to done, and a full disk
never costs a trial its row: the free space is checked before anything moves, a recording that cannot be
written is marked missing in the row, and a row that cannot be written is one line that still tells the
trial's outcome, exit 3."""

import csv
import json
import subprocess

import pytest
from conftest import targo

from targo.drivers.sim.objects import catalog
from targo.models.perception.segmentation import RegionGrowSegmenter
from targo.models.planning.antipodal import AntipodalPlanner
from targo.protocols import tracker as tracker_module
from targo.protocols.protocol import run_trials
from targo.protocols.sim_operator import SimOperator
from targo.protocols.trial import TrialOptions


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (a full disk after about three recordings), where this machine lets the test mount one."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2M", "tmpfs", str(mnt)], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # six trials on a real full disk; make test has the same failures injected, below
def test_a_disk_filling_while_recording_keeps_every_row(small_disk, tmp_path):
    p = targo(
        "run-trial",
        "--logs",
        small_disk,
        "--trials",
        "6",
        "--seed",
        "2",
        "--protocol",
        "full",
        "--planner",
        "antipodal",
        "--min-free-mb",
        "0",
        cwd=tmp_path,
        process=True,  # a writer thread that dies of a full disk must not outlive it into other tests
    )
    assert p.returncode == 3, p.stderr  # trials ended badly (recordings lost): not 0, not "nothing was done"
    assert "Traceback" not in p.stderr and "have no recording" in p.stdout
    rows = _rows(small_disk / "full" / "trials.csv")
    assert [r["trial_id"] for r in rows] == [f"full-{i:04d}" for i in range(1, 7)]
    assert all(r["outcome"] in ("success", "failure") for r in rows)
    kept = [r for r in rows if r["recording"].startswith("recordings/")]
    lost = [r for r in rows if r["recording"].startswith("missing: ")]
    assert kept and lost and len(kept) + len(lost) == 6
    for r in kept:
        assert (small_disk / "full" / r["recording"]).stat().st_size > 10_000
    assert not list((small_disk / "full" / "recordings").glob("*.partial"))
    # the disk is still full: the next run is refused before anything moves
    again = targo(
        "run-trial", "--logs", small_disk, "--trials", "2", "--seed", "20", "--protocol", "full", cwd=tmp_path
    )
    assert again.returncode == 2, again.stderr
    (line,) = [x for x in again.stderr.splitlines() if x.startswith("targo: error")]
    assert "less than the 16 MB a trial's recording and row need (--min-free-mb): nothing moved" in line
    assert len(_rows(small_disk / "full" / "trials.csv")) == 6


def test_a_row_that_cannot_be_written_tells_the_outcome(tmp_path):
    """The CSV's write fails in the real process (a file-size limit: writes past it fail as on a full disk)."""
    import resource
    import sys

    from conftest import TARGO

    logs = tmp_path / "logs"
    args = ["--logs", logs, "--trials", "1", "--protocol", "p", "--no-record", "--planner", "antipodal"]
    tracker = tracker_module.Tracker(logs / "p").open()
    objects = list(catalog())
    for i in range(1, 300):  # a file larger than any other the trial writes (the sim's URDF copies)
        tracker.append(tracker_module.TrialRow(trial_id=f"p-{i:04d}", outcome="success", seed=i, objects=objects))
    size = tracker.path.stat().st_size

    def limit():  # CPython ignores SIGXFSZ: a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (size + 10, size + 10))

    p = subprocess.run(
        [*TARGO, "run-trial", *args, "--seed", "3"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        preexec_fn=limit,
        timeout=300,
    )
    assert p.returncode == 3, p.stderr
    assert "Traceback" not in p.stderr and sys.platform.startswith("linux")
    (line,) = [x for x in p.stderr.splitlines() if x.startswith("targo: error")]
    assert line.startswith("targo: error: trial p-0300 ended ") and "but its row could not be written" in line
    assert "the file is as it was before" in line
    assert len(_rows(logs / "p" / "trials.csv")) == 299  # the earlier rows intact


def test_a_recording_that_cannot_be_written_is_marked_missing_in_its_row(sim_cell, tmp_path, monkeypatch):
    """The same without a tmpfs: the recording's writer fails as a full disk makes it (the row that cannot be
    written is the test above, through the real process)."""
    import rerun as rr

    def broken_flush(self, *a, **k):
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rr.RecordingStream, "flush", broken_flush)
    kwargs = dict(logs=tmp_path, protocol="w", trials=1, seed=5)
    args = (sim_cell, SimOperator(catalog()), AntipodalPlanner(), RegionGrowSegmenter(), TrialOptions(level="easy"))
    (result,) = list(run_trials(*args, **kwargs))
    assert result.row.recording == "missing: RuntimeError: File-writer thread shut down prematurely"
    assert result.recording is None and not list((tmp_path / "w" / "recordings").glob("*"))
    (row,) = _rows(tmp_path / "w" / "trials.csv")
    assert row["recording"].startswith("missing: ") and row["outcome"] == result.row.outcome


@pytest.mark.slow
def test_full_protocol_of_ten_rounds_per_level(tmp_path):
    logs = tmp_path / "logs"
    for k, level in enumerate(("easy", "medium", "hard")):
        run = targo(
            "run-trial",
            "--level",
            level,
            "--trials",
            "10",
            "--protocol",
            "paper",
            "--logs",
            logs,
            "--seed",
            500 + 100 * k,
            "--no-record",
            timeout=900,
        )
        assert run.returncode == 0, run.stderr
    status = json.loads(targo("protocol", "status", "--protocol", "paper", "--logs", logs, "--json").stdout)
    by_level = {r["level"]: r for r in status["status"]}
    for level in ("easy", "medium", "hard"):
        assert by_level[level]["trials"] == 10 and by_level[level]["remaining"] == 0
    report = json.loads(targo("protocol", "report", "--protocol", "paper", "--logs", logs, "--json").stdout)
    assert [r["level"] for r in report["levels"]] == ["easy", "medium", "hard"]
    assert sum(b["trials"] for b in report["bins"]) == 30
    for r in report["levels"]:
        lo, hi = r["ci95"]
        assert lo <= r["success_rate"] <= hi
