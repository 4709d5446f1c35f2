"""The trials CSV: whole rows, torn-line repair, resumption, and a trial process killed mid-way."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import targo
from fuzz_tally import Tally
from scenes import make_fifo

from targo.core.errors import StorageError
from targo.protocols.tracker import COLUMNS, SCHEMA, Tracker, TrialRow


def _row(i, outcome="success", **more):
    return TrialRow(
        trial_id=f"p-{i:04d}",
        outcome=outcome,
        objects=["a", "b,c"],
        stage_timings={"plan": 0.1},
        occlusion_level=0.5,
        seed=i,
        **more,
    )


def _records(folder: Path) -> list[dict]:
    with open(folder / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_append_and_read_back(tmp_path):
    t = Tracker(tmp_path / "p").open()
    t.append(_row(1))
    t.append(_row(2, "failure"))
    rows = t.rows()
    assert [r.trial_id for r in rows] == ["p-0001", "p-0002"]
    assert rows[0] == _row(1) and rows[1].outcome == "failure"  # read back as written, typed
    assert rows[0].objects == ["a", "b,c"] and rows[0].grasp_width is None  # a cell never filled: None
    assert t.next_trial_id("p") == "p-0003"
    with open(t.path, newline="") as f:
        assert next(csv.reader(f)) == list(COLUMNS)


def test_rejects_incomplete_rows(tmp_path):
    t = Tracker(tmp_path).open()
    with pytest.raises(ValueError):
        t.append(TrialRow(outcome="success"))  # no trial id
    with pytest.raises(ValueError):
        t.append(_row(1, "maybe"))
    assert t.rows() == []


def test_torn_last_line_is_cut_on_open(tmp_path):
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    with open(t.path, "a") as f:
        f.write("p-0002,2026-01-01,sim-cell,antip")  # a kill during the write
    assert [r.trial_id for r in t.rows()] == ["p-0001"]  # readers skip it
    Tracker(tmp_path).open()  # the next run repairs it
    assert t.path.read_text().endswith("\n")
    t.append(_row(2))
    assert [r.trial_id for r in t.rows()] == ["p-0001", "p-0002"]


def test_foreign_csv_is_refused(tmp_path):
    (tmp_path / "trials.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(StorageError, match="not a targo trials file"):
        Tracker(tmp_path).open()


def _data_rows(path):
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_killed_trial_process_keeps_earlier_rows_and_resumes(tmp_path):
    """SIGKILL a `targo run-trial --trials 6` once it has written a row; the CSV keeps complete rows only and
    a second run continues the numbering."""
    logs = tmp_path / "logs"
    csv_path = logs / "crash" / "trials.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "targo",
            "run-trial",
            "--trials",
            "6",
            "--protocol",
            "crash",
            "--logs",
            str(logs),
            "--seed",
            "11",
            "--planner",
            "antipodal",  # the tracker is under test, not the planner: the quickest trials
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 240
        while time.time() < deadline and len(_data_rows(csv_path)) < 1:
            time.sleep(0.2)
        time.sleep(0.7)  # well inside the next trial
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = _data_rows(csv_path)
    assert 1 <= len(rows) < 6
    for r in rows:
        assert r["outcome"] in ("success", "failure") and r["schema"] == str(SCHEMA)
        assert r["recording"].endswith(".rrd") and (logs / "crash" / r["recording"]).exists()
    ids = [r["trial_id"] for r in rows]
    assert ids == [f"crash-{i:04d}" for i in range(1, len(rows) + 1)]
    # the trial in progress left at most a .partial recording, never a finished one without a row
    finished = sorted(p.name for p in (logs / "crash" / "recordings").glob("*.rrd"))
    assert finished == sorted(f"{i}.rrd" for i in ids)

    out = targo(
        "run-trial", "--trials", 1, "--protocol", "crash", "--logs", logs, "--seed", 40, "--planner", "antipodal",
        "--no-record",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows2 = _data_rows(csv_path)
    assert [r["trial_id"] for r in rows2[: len(rows)]] == ids
    assert rows2[-1]["trial_id"] == f"crash-{len(rows) + 1:04d}" and len(rows2) == len(rows) + 1


# SIGTERM goes through the same handler as SIGINT: its real process is in the slow suite
@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_interrupted_trial_is_recorded_as_aborted(tmp_path, sig):
    """Ctrl-C (or SIGTERM) mid-trial: the arm stops, the trial gets an `aborted` row and a finished recording,
    and the command exits non-zero."""
    logs = tmp_path / "logs"
    csv_path = logs / "int" / "trials.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "targo",
            "run-trial",
            "--trials",
            "5",
            "--protocol",
            "int",
            "--logs",
            str(logs),
            "--seed",
            "3",
            "--planner",
            "antipodal",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 240
    while time.time() < deadline and len(_data_rows(csv_path)) < 1:
        time.sleep(0.2)
    time.sleep(0.7)
    assert proc.poll() is None
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig and "interrupted" in err and "Traceback" not in err  # 130, 143
    rows = _data_rows(csv_path)
    assert rows[-1]["outcome"] == "aborted" and rows[-1]["failure_reason"] == "interrupted"
    assert all(r["outcome"] in ("success", "failure") for r in rows[:-1])
    assert (logs / "int" / rows[-1]["recording"]).exists()


def _older_file(tmp_path: Path, columns: tuple, schema: str, outcome: str) -> Path:
    """A protocol folder whose trials.csv has an older schema's header and one row of it."""
    d = tmp_path / "p"
    d.mkdir()
    old = {c: "" for c in columns} | {"trial_id": "p-0001", "outcome": outcome, "schema": schema}
    with open(d / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerow(old)
    return d


def test_a_schema_2_file_gains_the_checkpoint_column(tmp_path):
    """Protocols recorded before schema 3 keep their rows (naming no checkpoint) and take new rows."""
    from targo.protocols.tracker import COLUMNS_V2

    d = _older_file(tmp_path, COLUMNS_V2, "2", "success")
    t = Tracker(d).open()
    t.append(_row(2, checkpoint={"path": "/x/targo-net-lite.pt", "sha256": "ab" * 32}))
    rows = t.rows()
    assert [r.trial_id for r in rows] == ["p-0001", "p-0002"]
    assert rows[0].checkpoint is None and rows[1].checkpoint["sha256"] == "ab" * 32
    assert [r["schema"] for r in _records(d)] == ["2", str(SCHEMA)]  # each row keeps its schema
    assert rows[0].gripper_object == ""  # and the column schema 4 added
    assert not list(d.glob("*.upgrade"))


def test_a_schema_3_file_gains_the_gripper_object_column(tmp_path):
    """Protocols recorded before schema 4 keep their rows (no gripper detection) and take new rows that
    say what the gripper detected."""
    from targo.protocols.tracker import COLUMNS_V3

    d = _older_file(tmp_path, COLUMNS_V3, "3", "failure")
    assert Tracker(d).rows()[0].gripper_object == ""  # read before the upgrade: the column is empty
    t = Tracker(d).open()
    t.append(_row(2, gripper_object="yes"))
    rows = t.rows()
    assert [r.gripper_object for r in rows] == ["", "yes"]
    assert [r["schema"] for r in _records(d)] == ["3", str(SCHEMA)]
    assert (d / "trials.csv").read_text().splitlines()[0] == ",".join(COLUMNS)


# ------------------------------------------------------------------ reproductions of hostile input
def test_a_header_only_file_without_its_newline_is_repaired(tmp_path):
    path = tmp_path / "trials.csv"
    path.write_text(",".join(COLUMNS))  # the header, torn before its newline
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    assert [r.trial_id for r in t.rows()] == ["p-0001"]
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    Tracker(tmp_path).open()  # and the protocol stays usable


def test_a_torn_row_with_a_quoted_newline_is_cut_whole(tmp_path):
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    with open(t.path, "a") as f:  # a row whose quoted field held a newline, torn after it
        f.write('p-0002,2026-01-01,sim-cell,antipodal,,,,,,aborted,"internal error: [[1 2]\n [3')
    assert [r.trial_id for r in t.rows()] == ["p-0001"]
    Tracker(tmp_path).open()
    t.append(_row(2))
    t.append(_row(3))
    assert [r.trial_id for r in t.rows()] == ["p-0001", "p-0002", "p-0003"]
    assert t.next_trial_id("p") == "p-0004"


def test_no_row_holds_a_raw_newline(tmp_path):
    t = Tracker(tmp_path).open()
    t.append(_row(1, failure_reason="internal error: [[1 2]\n [3 4]]\r\nend"))
    assert t.path.read_text().count("\n") == 2
    assert t.rows()[0].failure_reason == "internal error: [[1 2]  [3 4]] end"


def test_a_write_that_cannot_complete_leaves_the_file_as_it_was(tmp_path, monkeypatch):
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    before = t.path.read_bytes()
    real_write, calls = os.write, []

    def short_then_full(fd, data):  # a disk that takes 10 bytes, then nothing
        calls.append(len(data))
        if len(calls) == 1:
            return real_write(fd, data[:10])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", short_then_full)
    with pytest.raises(StorageError, match="No space left on device.*as it was"):
        t.append(_row(2))
    monkeypatch.setattr(os, "write", real_write)
    assert t.path.read_bytes() == before and len(calls) == 2
    t.append(_row(2))  # short writes that go on complete
    assert [r.trial_id for r in t.rows()] == ["p-0001", "p-0002"]


def _open_at(path, start):
    while time.time() < start:
        pass
    Tracker(path).open()


def test_processes_creating_a_protocol_at_once_write_one_header(tmp_path):
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    for k in range(15):
        d = tmp_path / f"p{k}"
        start = time.time() + 0.3
        procs = [ctx.Process(target=_open_at, args=(d, start)) for _ in range(6)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        assert (d / "trials.csv").read_text() == ",".join(COLUMNS) + "\n", k


@pytest.mark.parametrize(
    "damage, why",
    [
        (lambda text: text.replace("success", "weird"), "outcome 'weird'"),
        (lambda text: text + "garbage\n", "a row of 1 fields"),
        (lambda text: text.replace("p-0001", "nonsense"), "trial id 'nonsense'"),
    ],
)
def test_readers_validate_every_row(tmp_path, damage, why):
    t = Tracker(tmp_path / "p").open()
    t.append(_row(1))
    t.path.write_text(damage(t.path.read_text()))
    with pytest.raises(StorageError, match=why):
        t.rows()
    from conftest import targo

    for cmd in (
        ["protocol", "status", "--protocol", "p"],
        ["protocol", "report", "--protocol", "p"],
        ["review", "p-0001", "--protocol", "p", "--print"],
    ):
        p = targo(*cmd, "--logs", tmp_path)
        assert p.returncode != 0 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, cmd


def test_non_utf8_and_schema_1_files_are_one_line_refusals(tmp_path):
    from conftest import targo

    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "trials.csv").write_bytes(b"trial_id,\xff\xfe\n")
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "trials.csv").write_text("trial_id,outcome,schema\np-0001,success,1\n")
    for name, why in (("bin", "not UTF-8"), ("old", "header differs")):
        with pytest.raises(StorageError, match=why):
            Tracker(tmp_path / name).rows()
        p = targo("protocol", "status", "--protocol", name, "--logs", tmp_path)
        assert p.returncode != 0 and why in p.stderr and "Traceback" not in p.stderr


def test_review_stays_inside_the_protocol_folder(tmp_path):
    from conftest import targo

    t = Tracker(tmp_path / "p").open()
    t.append(_row(1, recording="../../../../etc/passwd"))
    p = targo("review", "p-0001", "--protocol", "p", "--logs", tmp_path, "--print")
    assert p.returncode != 0 and "outside its protocol's folder" in p.stderr
    for bad in ("../../../etc", "/etc"):
        p = targo("review", "p-0001", "--protocol", bad, "--logs", tmp_path, "--print")
        assert p.returncode != 0 and "protocol name" in p.stderr and "Traceback" not in p.stderr


def _good_trials(folder) -> bytes:
    good = Tracker(folder).open()
    for i in range(1, 5):
        good.append(_row(i, "failure" if i % 2 else "success"))
    return good.path.read_bytes()


def damage_outcome(data: bytes, at: int, cut: int, junk: bytes, insert: bool, folder) -> str:
    """`data` with `junk` inserted at `at` (or written over `cut` bytes there), read as status and report
    do, repaired and appended to: "rows", "refused" (one StorageError line), "traceback", or "lost" when a
    row wholly before the damage is not read back as written or the appended row is not the last."""
    from targo.protocols.report import report, status

    broken = data[:at] + junk + data[at + (0 if insert else cut) :]
    (folder / "trials.csv").write_bytes(broken)
    whole = data[:at].count(b"\n") - 1  # rows (after the header) that end before the damage
    want = [f"p-{i:04d}" for i in range(1, whole + 1)]
    t = Tracker(folder)
    try:
        rows = t.rows()
        report(rows), status(rows)
        if [r.trial_id for r in rows[: len(want)]] != want:
            return "lost"
        t.open().append(_row(9))
        rows = t.rows()
        if [r.trial_id for r in rows[: len(want)]] != want or rows[-1].trial_id != "p-0009":
            return "lost"
        return "rows"
    except StorageError as e:
        return "refused" if "\n" not in str(e) else "traceback"
    except Exception:
        return "traceback"


def test_the_damage_oracle_tells_them_apart(tmp_path_factory):
    data = _good_trials(tmp_path_factory.mktemp("good"))
    assert damage_outcome(data, len(data), 0, b"", True, tmp_path_factory.mktemp("a")) == "rows"
    assert damage_outcome(data, 0, 10, b"", False, tmp_path_factory.mktemp("b")) == "refused"  # the header
    assert damage_outcome(data, len(data) - 5, 0, b"\xff\xfe", True, tmp_path_factory.mktemp("c")) == "refused"


def test_a_damaged_trials_file_reads_as_rows_or_one_line_never_a_traceback(tmp_path_factory):
    """Fuzz: cut, overwrite or insert random bytes anywhere in a good trials.csv; reading it (as
    status, report and review do), repairing it and appending to it give rows or one StorageError, and no row
    before the damage is lost. The default suite runs 300 files; `make test-slow` 10,000."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    data = _good_trials(tmp_path_factory.mktemp("good"))

    @settings(max_examples=300, deadline=None)
    @given(st.integers(0, len(data)), st.integers(0, 40), st.binary(max_size=40), st.booleans())
    def damaged(at, cut, junk, insert):
        outcome = damage_outcome(data, at, cut, junk, insert, tmp_path_factory.mktemp("fuzz"))
        assert outcome in ("rows", "refused"), (at, cut, junk, insert, outcome)

    damaged()


@pytest.mark.slow
def test_ten_thousand_damaged_trials_files(tmp_path_factory, capsys):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    data = _good_trials(tmp_path_factory.mktemp("good"))
    tally = Tally("trials.csv")

    @settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.integers(0, len(data)), st.integers(0, 40), st.binary(max_size=40), st.booleans())
    def damaged(at, cut, junk, insert):
        t = time.perf_counter()
        tally.add(damage_outcome(data, at, cut, junk, insert, tmp_path_factory.mktemp("fuzz", numbered=True)), t)

    damaged()
    tally.report(capsys)
    assert tally.total >= 10_000 and set(tally.counts) <= {"rows", "refused"} and not tally.hangs


# ------------------------------------------------------------------ a row once written is never lost
def test_a_whole_last_row_without_its_newline_is_completed_not_cut(tmp_path):
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    t.append(_row(2, "failure"))
    t.path.write_bytes(t.path.read_bytes().rstrip(b"\n"))  # printf '%s' "$(cat trials.csv)" > trials.csv
    assert [r.trial_id for r in t.rows()] == ["p-0001", "p-0002"]  # read as it stands
    Tracker(tmp_path).open()  # the next run completes it
    assert t.path.read_bytes().endswith(b"\n")
    assert t.next_trial_id("p") == "p-0003"
    t.append(_row(3))
    assert [r.trial_id for r in t.rows()] == ["p-0001", "p-0002", "p-0003"]


def test_a_trial_id_whose_recording_exists_is_never_handed_out(tmp_path):
    t = Tracker(tmp_path).open()
    t.append(_row(1))
    rec = tmp_path / "recordings"
    rec.mkdir()
    (rec / "p-0002.rrd").write_bytes(b"x")  # a trial whose row was removed by hand
    (rec / "q-0009.rrd").write_bytes(b"x")  # another protocol's name: not this one's
    assert t.next_trial_id("p", rec) == "p-0003"


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), pytest.param("SIGTERM", 143, marks=pytest.mark.slow)])
def test_an_interrupt_while_open3d_loads_exits_with_the_signals_code(tmp_path, sig, code):
    """Open3D interrupted halfway through its import reports leaks at shutdown and turned the exit into 1; the
    heavy libraries now load whole before the first trial, an interrupt waiting until they have."""
    from conftest import PLUGINS, TARGO

    hook = PLUGINS / "signal_in_import"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(hook), os.environ.get("PYTHONPATH", "")]))
    for after in ("0.3", "1.0"):
        env.update(TARGO_TEST_SIGNAL_IN_IMPORT=sig, TARGO_TEST_SIGNAL_AFTER=after)
        p = subprocess.run(
            [
                *TARGO,
                "run-trial",
                "--logs",
                tmp_path / "logs",
                "--trials",
                "2",
                "--seed",
                "1",
                "--planner",
                "antipodal",
                "--no-record",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert p.returncode == code, (after, p.returncode, p.stderr[-2000:])
        assert "Traceback" not in p.stderr and p.stderr.rstrip().endswith("targo: interrupted")


@pytest.mark.parametrize(
    "make, what, left, timeout",
    [  # only a FIFO could hang the command: that case runs in a process with a timeout
        (lambda d: make_fifo(d / "trials.csv"), "the trials file", "is a FIFO, not a file", 120),
        (lambda d: (d / ".lock").mkdir(parents=True), "the protocol's lock file", "is a folder, not a file", None),
        (
            lambda d: (d.mkdir(parents=True), (d / "recordings").write_text("x")),
            "the recordings folder",
            "exists and is not a folder",
            None,
        ),
    ],
)
def test_special_files_in_a_protocol_folder_are_one_line_before_anything_is_made(tmp_path, make, what, left, timeout):
    d = tmp_path / "logs" / "p"
    make(d)
    before = sorted(os.listdir(d))
    p = targo("run-trial", "--logs", tmp_path / "logs", "--protocol", "p", "--planner", "antipodal", timeout=timeout)
    assert p.returncode == 2, p.stderr
    (line,) = p.stderr.strip().splitlines()[-1:]
    assert line.startswith(f"targo: error: {what} ") and line.endswith(left), line
    assert sorted(os.listdir(d)) == before  # nothing created beside it


def test_a_fifo_for_trials_csv_does_not_hang_the_report(tmp_path):
    make_fifo(tmp_path / "logs" / "p" / "trials.csv")
    for cmd in (("protocol", "report"), ("protocol", "status")):
        p = targo(*cmd, "--protocol", "p", "--logs", tmp_path / "logs", timeout=60)
        assert p.returncode == 2 and "is a FIFO, not a file" in p.stderr and "Traceback" not in p.stderr


def test_a_protocol_named_like_a_rehearsal_is_refused(tmp_path):
    p = targo("run-trial", "--protocol", "x-dry-run", "--logs", tmp_path / "logs", "--planner", "antipodal")
    assert p.returncode == 2 and "protocol names ending in -dry-run hold the rehearsals of --dry-run" in p.stderr
    assert not (tmp_path / "logs").exists()
