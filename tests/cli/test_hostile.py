"""The hostile audit's smaller findings: special files where targo's files belong, plugins that exit or
break, bad emulator arguments, paths with spaces, protocol names that collide, warnings that doubled a
one-line error."""

import json
import os
import shlex

import pytest
from conftest import plugin_site, targo


@pytest.fixture
def exiting_plugin(tmp_path):
    return plugin_site(
        tmp_path,
        "exits",
        "gripper.exits = exits_at_import:Gripper\ngripper.raising = raising_driver:RaisingGripper\n",
    )[1]


def test_a_plugin_calling_sys_exit_at_import_is_one_line_not_success(tmp_path, exiting_plugin):
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[gripper]\ntype = "exits"\n')
    want = "gripper driver 'exits' failed to load from exits_at_import:Gripper: it called sys.exit(0) at import"
    for args in (
        ("run-trial", "--cell", cfg, "--logs", tmp_path / "logs"),
        ("drivers", "check", "--cell", cfg, "--json"),
    ):
        p = targo(*args, env=exiting_plugin)
        assert p.returncode != 0, args
        assert want in p.stderr + p.stdout and "Traceback" not in p.stderr
    listed = targo("drivers", "list", "--json", env=exiting_plugin)  # one broken plugin spoils no listing
    assert listed.returncode == 0, listed.stderr
    rows = {(r["kind"], r["type"]): r for r in json.loads(listed.stdout)}
    assert want in rows[("gripper", "exits")]["error"] and "error" not in rows[("gripper", "raising")]
    assert rows[("arm", "sim")]["options"]


def _fifo(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)


@pytest.mark.parametrize(
    "make, what, left",
    [
        (lambda d: _fifo(d / "trials.csv"), "the trials file", "is a FIFO, not a file"),
        (lambda d: (d / ".lock").mkdir(parents=True), "the protocol's lock file", "is a folder, not a file"),
        (
            lambda d: (d.mkdir(parents=True), (d / "recordings").write_text("x")),
            "the recordings folder",
            "exists and is not a folder",
        ),
    ],
)
def test_special_files_in_a_protocol_folder_are_one_line_before_anything_is_made(tmp_path, make, what, left):
    d = tmp_path / "logs" / "p"
    make(d)
    before = sorted(os.listdir(d))
    p = targo("run-trial", "--logs", tmp_path / "logs", "--protocol", "p", "--planner", "antipodal", timeout=120)
    assert p.returncode == 2, p.stderr
    (line,) = p.stderr.strip().splitlines()[-1:]
    assert line.startswith(f"targo: error: {what} ") and line.endswith(left), line
    assert sorted(os.listdir(d)) == before  # nothing created beside it


def test_a_fifo_for_trials_csv_does_not_hang_the_report(tmp_path):
    _fifo(tmp_path / "logs" / "p" / "trials.csv")
    for cmd in (("protocol", "report"), ("protocol", "status")):
        p = targo(*cmd, "--protocol", "p", "--logs", tmp_path / "logs", timeout=60)
        assert p.returncode == 2 and "is a FIFO, not a file" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize(
    "args, why",
    [
        (("--port", "99999"), "Invalid value for '--port'"),
        (("--port", "-1"), "Invalid value for '--port'"),
        (("--port", "0"), "Invalid value for '--port'"),
        (("--object-at", "nan"), "--object-at must be a width from 0 to 0.2 m, got nan"),
    ],
)
def test_emulator_arguments_are_checked(args, why):
    p = targo("drivers", "emulate", "robotiq-2f", *args, timeout=60)
    assert p.returncode == 2 and why in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_a_protocol_named_like_a_rehearsal_is_refused(tmp_path):
    p = targo("run-trial", "--protocol", "x-dry-run", "--logs", tmp_path / "logs", "--planner", "antipodal")
    assert p.returncode == 2 and "protocol names ending in -dry-run hold the rehearsals of --dry-run" in p.stderr
    assert not (tmp_path / "logs").exists()


def test_paths_with_spaces_are_quoted_and_warnings_wait_for_verbose(tmp_path):
    logs = tmp_path / "my logs"
    stale = logs / "p" / "recordings" / "p-0009.rrd.partial"  # a killed run's leftover: removed with a warning
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"x")
    p = targo("run-trial", "--logs", logs, "--protocol", "p", "--planner", "antipodal", "--seed", "3", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "WARNING" not in p.stderr  # library warnings print with -v only
    line = next(x for x in p.stdout.splitlines() if x.startswith("Open one with:"))
    cmd = shlex.split(line.split(":", 1)[1])
    assert cmd[cmd.index("--logs") + 1] == str(logs)  # one argument, spaces and all
    rerun_line = next(x for x in p.stdout.splitlines() if x.strip().startswith("or:"))
    assert shlex.split(rerun_line.split(":", 1)[1])[1] == str(logs / "p" / "recordings" / "p-0001.rrd")
    v = targo(
        "-v",
        "run-trial",
        "--logs",
        logs,
        "--protocol",
        "q",
        "--planner",
        "antipodal",
        "--seed",
        "3",
        "--no-record",
        cwd=tmp_path,
    )
    assert v.returncode == 0 and "INFO" in v.stderr


def test_a_fifo_where_an_input_file_belongs_is_one_line(tmp_path):
    """cell.toml, a checkpoint, a calibration, replay frames, a data set's setup.json: each read would block
    on a FIFO forever."""
    for name in ("cell.toml", "w.pt", "calib.json", "frames.npz", "data/setup.json"):
        _fifo(tmp_path / name)
    calls = [
        (("run-trial", "--cell", tmp_path / "cell.toml"), "cell config"),
        (("run-trial", "--planner", "giga", "--checkpoint", tmp_path / "w.pt"), "checkpoint"),
        (("run-trial", "--planner", "antipodal", "--calibration", tmp_path / "calib.json"), "calibration file"),
        (("dataset", "info", tmp_path / "data"), "the data set's setup.json"),
    ]
    replay = tmp_path / "replay.toml"
    replay.write_text(
        f'[camera]\ntype = "replay"\nframes = "{tmp_path / "frames.npz"}"\n[arm]\ntype = "kinematic"\n'
        '[gripper]\ntype = "sim"\n'
    )
    calls.append((("drivers", "check", "--cell", replay, "--json"), "replay frames"))
    for args, what in calls:
        p = (
            targo(*args, "--logs", tmp_path / "logs", timeout=120)
            if args[0] == "run-trial"
            else targo(*args, timeout=120)
        )
        out = p.stderr + p.stdout
        assert p.returncode in (2, 3) and f"{what} " in out and "is a FIFO, not a file" in out, (args, out[-500:])
        assert "Traceback" not in p.stderr
