"""The command line: help, the error paths (one line, non-zero, nothing written) and a real run."""

import csv
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import targo
from scenes import make_fifo


def _one_line_error(proc, *words):
    assert proc.returncode != 0
    err = proc.stderr.strip()
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


def test_help_lists_every_command():
    out = targo("--help", process=True)  # the real console command, in its own process
    assert out.returncode == 0
    for cmd in ("run-trial", "review", "protocol", "drivers"):
        assert cmd in out.stdout
    for sub in (["run-trial"], ["review"], ["protocol", "status"], ["protocol", "report"], ["drivers", "list"]):
        h = targo(*sub, "--help")
        assert h.returncode == 0 and "Usage" in h.stdout and len(h.stdout) > 200


def test_the_command_table_loads_every_command_with_its_listed_help():
    """`targo --help` lists commands from app.COMMANDS without importing them; each entry must load the
    command it names, and its help must be where that command's own help starts."""
    import sys

    from targo import app

    for name, (module, _, listed) in app.COMMANDS.items():
        cmd = app.load_command(name)
        assert f"targo.{module}" in sys.modules
        own = " ".join((cmd.help or "").split())
        assert own.startswith(listed), (name, own[:120])


def test_help_imports_no_command_module():
    import subprocess
    import sys

    code = (
        "import sys\nfrom targo.app import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in sys.modules if m.startswith('targo.cmd_') or m.split('.')[0] in "
        "('torch', 'open3d', 'pybullet', 'scipy', 'cv2', 'rerun')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_exit_codes_come_from_one_table():
    from targo import exit_codes
    from targo.core import errors

    class Subclassed(errors.GripperFault):
        pass

    assert exit_codes.exit_code_for(errors.ConfigError("x")) == exit_codes.BAD_INPUT == 2
    assert exit_codes.exit_code_for(Subclassed("x")) == exit_codes.DEVICE == 3
    assert exit_codes.exit_code_for(errors.UnreachableError("x")) == exit_codes.DEVICE
    assert exit_codes.exit_code_for(errors.SafetyLimitError("x")) == exit_codes.LIMIT == 4
    assert exit_codes.exit_code_for(errors.NotReadyError("x")) == exit_codes.NOT_READY == 5
    assert not any(hasattr(cls, "exit_code") for cls, _ in exit_codes.ERROR_CODES)


@pytest.mark.parametrize(
    "args, words",
    [
        (["run-trial", "--bogus"], "No such option: --bogus"),
        (["run-trial", "--trials", "0"], "--trials"),
        (["datagen", "--out", "x", "--scenes", "0"], "--scenes"),
        (["train", "grasp", "--data", "x", "--epochs", "0"], "--epochs"),
        (["run-trial", "--seed", "-5"], "--seed"),
        (["datagen", "--out", "x", "--seed", "-1"], "--seed"),
        (["benchmark", "--seed", "-5"], "--seed"),
        (["select", "--seed", "-5"], "--seed"),
        (["benchmark", "--workspace-size", "nan"], "--workspace-size"),
    ],
)
def test_bad_command_lines_are_usage_errors(tmp_path, args, words):
    p = targo(*args, cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    (line,) = p.stderr.strip().splitlines()  # one line, not click's usage block
    assert line.startswith("targo: error: ") and words in line and f"'targo {args[0]}" in line
    assert not any(tmp_path.iterdir())


def test_unknown_level(tmp_path):
    p = targo("run-trial", "--level", "extreme", "--logs", tmp_path, process=True)  # bad input, as a process exits
    _one_line_error(p, "unknown level 'extreme'", "easy, hard, medium")
    assert not any(tmp_path.iterdir())


def test_unknown_planner(tmp_path):
    p = targo("run-trial", "--planner", "magic", "--logs", tmp_path)
    _one_line_error(p, "unknown planner 'magic'", "antipodal")
    assert not any(tmp_path.iterdir())


def test_unknown_driver(tmp_path):
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "lab"\n[gripper]\ntype = "robotiq-9000"\n')
    p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs")
    _one_line_error(p, "unknown gripper driver 'robotiq-9000'", "known: ", "robotiq-2f", "sim")
    assert not (tmp_path / "logs" / "default" / "trials.csv").exists()


@pytest.mark.parametrize(
    "text, words",
    [
        ("[cell\nname = 1", ["not valid TOML"]),
        ("[sim]\ndepth_noise = 'loud'\n", ['[sim] depth_noise: expected a number, got "loud"']),
        ("[cell]\nname = 3\n", ["[cell] name: expected a string, got 3"]),
        ("[cell]\nname = '../../tmp/evil'\n", ["[cell]: name must be 1-64 letters", "../../tmp/evil"]),
        ("[camera]\ntype = 7\n", ["[camera] type: expected a string, got 7"]),
        ("[safety]\nmax_speed = nan\n", ["[safety] max_speed: expected a finite number, got nan"]),
        ("[safety]\nmax_speed = 0\n", ["[safety]: max_speed must be a positive finite number"]),
        ("[motion]\nfree_speed = 0.3\n", ["[motion] free_speed = 0.3 is over [safety] max_speed = 0.25"]),
        (
            "[motion]\nfree_speed = 0.3\n[safety]\nmax_speed = 0.2\n",
            ["[motion] free_speed = 0.3 is over [safety] max_speed = 0.2"],
        ),
        ("[motion]\ngrasp_force = inf\n", ["[motion] grasp_force: expected a finite number"]),
        (
            '[camera]\ntype = "replay"\nframes = "f.npz"\n[arm]\ntype = "kinematic"\n[gripper]\ntype = "robotiq-2f"\nport = "/dev/ttyUSB0"\n',
            ["[cell] name: required for a real cell"],
        ),
        ("[robot]\ntype = 'x'\n", ["unknown section(s) robot"]),
        ("[sim]\nobjects = 'no/such/folder'\n", ["objects folder", "does not exist"]),
        (f"[sim]\nobjects = '{'x' * 300}'\n", ["[sim] objects: path too long (300 characters"]),
        ('[sim]\nobjects = "a\\u0000b"\n', ["[sim] objects: a path cannot hold a NUL"]),
        (f"[cell]\nname = 'x'\ncalibration = '{'c' * 256}.json'\n", ["[cell] calibration: path too long"]),
        ('[camera]\ntype = "replay"\nframes = "f\\u0000.npz"\n', ["[camera] frames: a path cannot hold a NUL"]),
    ],
)
def test_bad_config(tmp_path, text, words):
    cfg = tmp_path / "cell.toml"
    cfg.write_text(text)
    for dry in ([], ["--dry-run"]):
        p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", *dry)
        _one_line_error(p, *words)
        assert not (tmp_path / "logs").exists()  # not even an empty protocol folder


def test_missing_config(tmp_path):
    _one_line_error(targo("run-trial", "--cell", tmp_path / "nope.toml", "--logs", tmp_path), "does not exist")


def test_unwritable_logs(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    _one_line_error(targo("run-trial", "--logs", blocker / "logs"), "not writable")


def test_bad_protocol_name(tmp_path):
    _one_line_error(targo("run-trial", "--protocol", "../x", "--logs", tmp_path), "protocol name")


def test_report_without_trials(tmp_path):
    _one_line_error(targo("protocol", "report", "--logs", tmp_path), "no trials recorded")


def test_review_of_unknown_trial(tmp_path):
    _one_line_error(targo("review", "nope-0001", "--logs", tmp_path), "no trial 'nope-0001'")


def test_drivers_list():
    out = targo("drivers", "list")
    assert out.returncode == 0
    for kind in ("camera", "arm", "gripper"):
        assert kind in out.stdout
    assert "sim" in out.stdout


def _easy_trials(logs, trials: int, *more, env):
    """run-trial of protocol p1 at easy from seed 5."""
    args = ("--level", "easy", "--trials", str(trials), "--protocol", "p1", "--logs", logs, "--seed", "5")
    return targo("run-trial", *args, *more, env=env)


def test_trials_then_status_report_and_review(tmp_path, rerun_env):
    logs = tmp_path / "logs"
    run = _easy_trials(logs, 2, env=rerun_env)
    assert run.returncode == 0, run.stderr
    assert "p1-0001" in run.stdout and "p1-0002" in run.stdout and "targo review" in run.stdout
    assert "INFO" not in run.stderr  # no library log lines without -v / --log-level
    status = json.loads(targo("protocol", "status", "--protocol", "p1", "--logs", logs, "--json").stdout)
    easy = [r for r in status["status"] if r["level"] == "easy"][0]
    assert easy["trials"] == 2 and easy["remaining"] == 8 and easy["planner"] == "targo-net"  # the default
    report = json.loads(targo("protocol", "report", "--protocol", "p1", "--logs", logs, "--json").stdout)
    lvl = report["levels"][0]
    assert lvl["level"] == "easy" and lvl["trials"] == 2 and 0 <= lvl["successes"] <= 2
    assert lvl["ci95"][0] <= (lvl["success_rate"] or 0) <= lvl["ci95"][1]
    table = targo("protocol", "report", "--protocol", "p1", "--logs", logs)
    assert table.returncode == 0 and "Wilson" in table.stdout
    env = {k: v for k, v in rerun_env.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    rev = targo("review", "p1-0002", "--logs", logs, env=env)
    assert rev.returncode == 0 and "no display" in rev.stdout and "p1-0002.rrd" in rev.stdout
    # the same seeds again are the same evidence: skipped unless --repeat; a new seed runs
    again = _easy_trials(logs, 3, "--no-record", env=rerun_env)
    assert again.returncode == 0 and "skipped 2 trial(s), seeds 5, 6" in again.stdout and "p1-0003" in again.stdout
    rep = _easy_trials(logs, 1, "--no-record", "--repeat", env=rerun_env)
    assert rep.returncode == 0 and "p1-0004" in rep.stdout and "skipped" not in rep.stdout
    with open(logs / "p1" / "trials.csv", newline="") as f:
        seeds = [int(r["seed"]) for r in csv.DictReader(f)]
    assert seeds == [5, 6, 7, 5]


def test_second_run_on_a_busy_protocol_is_refused(tmp_path):
    import fcntl

    d = tmp_path / "logs" / "busy"
    d.mkdir(parents=True)
    with open(d / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        p = targo("run-trial", "--protocol", "busy", "--logs", tmp_path / "logs", "--no-record")
    _one_line_error(p, "in use by another run")
    assert [line for line in (d / "trials.csv").read_text().splitlines()][1:] == []  # header only


BOX_URDF = """<?xml version="1.0"?>
<robot name="{name}">
  <link name="base">
    <inertial><mass value="0.15"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><box size="{x} {y} {z}"/></geometry></visual>
    <collision><geometry><box size="{x} {y} {z}"/></geometry></collision>
  </link>
</robot>
"""


def test_trial_with_a_users_object_folder(tmp_path):
    objs = tmp_path / "objs"
    objs.mkdir()
    for i, (x, y, z) in enumerate(
        [
            (0.04, 0.05, 0.08),
            (0.045, 0.045, 0.1),
            (0.035, 0.07, 0.06),
            (0.05, 0.05, 0.05),
            (0.04, 0.06, 0.12),
            (0.03, 0.05, 0.09),
        ]
    ):
        (objs / f"block_{i}.urdf").write_text(BOX_URDF.format(name=f"block_{i}", x=x, y=y, z=z))
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "user-objects"\n[sim]\nobjects = "objs"\n')
    run = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--seed", "2", "--no-record")
    assert run.returncode == 0, run.stderr
    import csv

    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        row = list(csv.DictReader(f))[0]
    names = json.loads(row["objects"])
    assert row["cell"] == "user-objects" and len(names) >= 5
    assert set(names) <= {f"block_{i}" for i in range(6)} and row["target"] in names


def test_run_trial_json_and_the_log_level(tmp_path):
    """--json: stdout is the run as JSON, the per-trial lines go to stderr; -v logs each trial's outcome."""
    p = targo(
        "-v",
        "run-trial",
        "--level",
        "easy",
        "--trials",
        "1",
        "--seed",
        "3",
        "--no-record",
        "--json",
        "--logs",
        tmp_path / "logs",
    )
    assert p.returncode == 0, p.stderr
    run = json.loads(p.stdout)
    assert run["trials"] == 1 and run["rows"][0]["trial_id"] == "default-0001" and run["rows"][0]["seed"] == 3
    assert run["trials_csv"].endswith("trials.csv") and run["succeeded"] in (0, 1)
    assert "INFO targo.protocols.trial: trial default-0001: " in p.stderr
    _one_line_error(targo("--log-level", "loud", "drivers", "list"), "--log-level must be one of")


@pytest.mark.parametrize(
    "words,expected",
    [
        ("targo run-trial --planner t", ["targo-net", "targo-net-no-sc"]),
        ("targo run-trial --level ", ["easy", "hard", "medium"]),
        (
            "targo benchmark --planner ",
            ["antipodal", "edge-grasp", "giga", "giga-hr", "targo-net", "targo-net-no-sc", "vgn", "vn-edge-grasp"],
        ),
        ("targo train grasp --model gi", ["giga", "giga-aff", "giga-hr"]),
        ("targo select --segmenter ", ["region-grow", "sam"]),
    ],
)
def test_shell_completion_offers_the_fixed_choices(words, expected):
    """bash completion (`targo --install-completion`) of the options that take a name from a list."""
    env = dict(os.environ, _TARGO_COMPLETE="complete_bash", COMP_WORDS=words, COMP_CWORD=str(len(words.split(" ")) - 1))
    p = subprocess.run(
        [str(Path(sys.executable).with_name("targo"))], env=env, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == expected


def test_a_sim_cell_with_a_camera_that_has_no_ground_truth_is_refused(tmp_path):
    """A replay camera in an otherwise simulated cell: the simulated operator has no ground truth to click
    the target with, so the run is refused with one line before anything is written."""
    from targo.drivers.base import Intrinsics, RGBDFrame
    from targo.drivers.replay_camera import save_frames

    frame = RGBDFrame(
        np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), Intrinsics(640, 480, 540, 540, 320, 240), 0
    )
    save_frames(tmp_path / "f.npz", [frame])
    (tmp_path / "cell.toml").write_text('[camera]\ntype = "replay"\nframes = "f.npz"\n')
    p = targo("run-trial", "--cell", tmp_path / "cell.toml", "--level", "easy", "--logs", tmp_path / "logs")
    _one_line_error(p, "has none: use [camera] type", "replay camera")
    assert p.returncode == 2 and not (tmp_path / "logs").exists()


def test_an_output_path_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    """datagen, train and select check --out first: one line, and nothing written or overwritten."""
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    _one_line_error(targo("datagen", "--out", notes, "--scenes", "1", cwd=tmp_path), "exists and is not a folder")
    for out, why in ((notes, "is not a readable weights file"), (tmp_path, "is a folder")):
        p = targo("train", "grasp", "--model", "vgn", "--data", tmp_path / "no-data", "--out", out, cwd=tmp_path)
        _one_line_error(p, why)
    assert notes.read_text() == "my notes\n"
    for out, why in ((tmp_path, "is a folder"), (Path("/proc/no/x.rrd"), "is not writable")):
        _one_line_error(targo("select", "--point", "320,240", "--out", out, cwd=tmp_path), why)
    for args, why in [
        (("benchmark", "--scenes", "1", "--planner", "antipodal", "--out", notes), "exists and is not a folder"),
        (("calibrate", "--poses", "4", "--out", tmp_path), "is a folder"),  # before any pose is visited
        (("calibrate", "board", "--out", tmp_path / "board.xyz"), "give an image file"),
        (("dataset", "rebuild", tmp_path / "no-data", "--out", notes), "exists and is not a folder"),
        (("dataset", "slim", tmp_path / "no-data", "--out", notes), "exists and is not a folder"),
    ]:
        _one_line_error(targo(*args, cwd=tmp_path), why)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_select_refusing_its_prompt_writes_no_recording(tmp_path):
    p = targo("select", "--point", "5,5", "--out", tmp_path / "new" / "s.rrd", cwd=tmp_path)
    _one_line_error(p, "on the table or background")
    assert not any(tmp_path.iterdir())  # no recording, no .partial, no folder made for it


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
        make_fifo(tmp_path / name)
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
    argvs = [[*map(str, a), *(["--logs", str(tmp_path / "logs")] if a[0] == "run-trial" else [])] for a, _ in calls]
    # every call in one interpreter (start-up paid once), in a process so that a read that blocks cannot
    # outlast the timeout
    script = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); from conftest import run_in_process; "
        "print(json.dumps([(p.returncode, p.stdout + p.stderr) for p in map(run_in_process, json.loads(sys.argv[2]))]))"
    )
    p = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parents[1]), json.dumps(argvs)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    results = json.loads(p.stdout.splitlines()[-1])
    for (args, what), (code, out) in zip(calls, results):
        assert code in (2, 3) and f"{what} " in out and "is a FIFO, not a file" in out, (args, out[-500:])
        assert "Traceback" not in out
