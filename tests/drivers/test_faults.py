"""Faults in a trial: a camera timeout or dropped frame, a gripper fault, a lost Modbus link, an arm's
protective stop. Motion stops, the trial is recorded as aborted with the reason, the rows and recordings
before it are kept, the run ends there, and the exit code is non-zero."""

import csv
import subprocess

import pytest
from conftest import targo

from targo.drivers.emulators import ModbusEmulator, RobotiqModel


def _rows(logs):
    with open(logs / "default" / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    "kind, fault, at, trial, reason",
    [
        ("camera", "timeout", 2, 2, "CameraTimeout in capture"),
        ("camera", "dropped-frame", 1, 1, "CameraTimeout in capture: sim camera: frame dropped"),
        ("arm", "protective-stop", 3, 1, "ProtectiveStop in pre_grasp"),
        ("gripper", "fault", 3, 1, "GripperFault in close"),
        ("gripper", "fault", 2, 1, "GripperFault in pre_grasp"),  # the open before the approach: not "in plan"
        ("gripper", "disconnect", 5, 2, "ConnectionLost in setup"),
    ],
)
def test_sim_fault_drills(tmp_path, rerun_env, kind, fault, at, trial, reason):
    cfg = tmp_path / "cell.toml"
    cfg.write_text(f'[cell]\nname = "drill"\n[{kind}]\ntype = "sim"\nfault = "{fault}"\nfault_at = {at}\n')
    p = targo("run-trial", "--cell", cfg, "--trials", "3", "--seed", "5", "--logs", tmp_path / "logs", cwd=tmp_path)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    rows = _rows(tmp_path / "logs")
    assert len(rows) == trial  # the run stopped at the faulted trial
    assert all(r["outcome"] in ("success", "failure") for r in rows[:-1])
    last = rows[-1]
    assert last["outcome"] == "aborted" and last["failure_reason"].startswith(reason), last["failure_reason"]
    from targo.cmd_review import rerun_executable

    for r in rows:  # every trial's recording is complete, the faulted one included
        rrd = tmp_path / "logs" / "default" / r["recording"]
        v = subprocess.run(
            [rerun_executable(), "rrd", "verify", str(rrd)], capture_output=True, text=True, env=rerun_env, timeout=120
        )
        assert v.returncode == 0, v.stderr


def test_bad_fault_drill_config(tmp_path):
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[arm]\ntype = "sim"\nfault = "meltdown"\n')
    p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs")
    assert p.returncode == 2 and p.stderr.strip() == (
        'targo: error: [arm] fault: expected one of "protective-stop", got "meltdown"'
    )


@pytest.mark.parametrize(
    "drill, reason",
    [
        ("fault", "GripperFault in close: robotiq-2f: fault 0x0E: overcurrent"),
        ("drop", "ConnectionLost in close: robotiq-2f: lost the Modbus link"),
    ],
)
def test_modbus_gripper_faults_in_a_trial(tmp_path, drill, reason):
    """The sim's camera and arm with the Robotiq driver on the emulator: a fault or a pulled cable as the
    fingers close."""
    model = RobotiqModel(activation_time=0.1, stroke_time=0.3, fault_on_close=0x0E if drill == "fault" else None)
    with ModbusEmulator("robotiq-2f", model, 9, drop_on_close=drill == "drop") as emu:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(
            f'[cell]\nname = "bench"\n[gripper]\ntype = "robotiq-2f"\ntransport = "tcp"\n'
            f'host = "127.0.0.1"\nport = {emu.port}\ntimeout = 0.3\n'
        )
        p = targo(
            "run-trial",
            "--cell",
            cfg,
            "--trials",
            "2",
            "--seed",
            "5",
            "--logs",
            tmp_path / "logs",
            "--no-record",
            cwd=tmp_path,
        )
    assert p.returncode == 3, p.stdout + p.stderr
    (row,) = _rows(tmp_path / "logs")
    assert row["outcome"] == "aborted" and row["failure_reason"].startswith(reason), row["failure_reason"]
    assert any(c["activate"] for c in model.log) and any(c["go"] for c in model.log)  # it was activated and commanded


def test_a_real_gripper_in_the_sim_cell_moves_the_sim_fingers(tmp_path):
    """The Robotiq driver on its emulator in the simulated cell (bring-up): its commands are mirrored onto the
    sim's fingers, so a trial the sim gripper wins is won with it too, not judged "grasped another object"
    from the emulator's object-detected bit."""
    model = RobotiqModel(activation_time=0.05, stroke_time=0.1)
    with ModbusEmulator("robotiq-2f", model, 9) as emu:
        cfg = tmp_path / "cell.toml"
        cfg.write_text(
            f'[cell]\nname = "bench"\n[gripper]\ntype = "robotiq-2f"\ntransport = "tcp"\n'
            f'host = "127.0.0.1"\nport = {emu.port}\n'
        )
        p = targo(
            "run-trial",
            "--cell",
            cfg,
            "--level",
            "easy",
            "--trials",
            "1",
            "--seed",
            "1001",
            "--logs",
            tmp_path / "logs",
            "--no-record",
            cwd=tmp_path,
        )
    assert p.returncode == 0, p.stdout + p.stderr
    (row,) = _rows(tmp_path / "logs")
    assert row["outcome"] == "success", row["failure_reason"]
    assert any(c["go"] for c in model.log)  # the driver was commanded as well
