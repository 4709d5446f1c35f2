"""The Modbus emulators (targo.drivers.emulators) as a real gripper's peer: the Robotiq emulator's fault drills abort the trial with the driver's reason, and a real gripper driver against it moves the sim cell's fingers."""

import pytest
from conftest import targo
from scenes import default_rows

from targo.drivers.emulators import ModbusEmulator, RobotiqModel


def _bench_trial(tmp_path, port: int, extra: str, *args):
    """`targo run-trial` on the sim cell with the Robotiq driver on an emulator at `port` (`extra`: more
    [gripper] keys)."""
    cfg = tmp_path / "cell.toml"
    cfg.write_text(
        f'[cell]\nname = "bench"\n[gripper]\ntype = "robotiq-2f"\ntransport = "tcp"\n'
        f'host = "127.0.0.1"\nport = {port}\n{extra}'
    )
    return targo("run-trial", "--cell", cfg, *args, "--logs", tmp_path / "logs", "--no-record", cwd=tmp_path)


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
        p = _bench_trial(tmp_path, emu.port, "timeout = 0.3\n", "--trials", "2", "--seed", "5")
    assert p.returncode == 3, p.stdout + p.stderr
    (row,) = default_rows(tmp_path / "logs")
    assert row["outcome"] == "aborted" and row["failure_reason"].startswith(reason), row["failure_reason"]
    assert any(c["activate"] for c in model.log) and any(c["go"] for c in model.log)  # it was activated and commanded


def test_a_real_gripper_in_the_sim_cell_moves_the_sim_fingers(tmp_path):
    """The Robotiq driver on its emulator in the simulated cell (bring-up): its commands are mirrored onto the
    sim's fingers, so a trial the sim gripper wins is won with it too, not judged "grasped another object"
    from the emulator's object-detected bit."""
    model = RobotiqModel(activation_time=0.05, stroke_time=0.1)
    with ModbusEmulator("robotiq-2f", model, 9) as emu:
        p = _bench_trial(tmp_path, emu.port, "", "--level", "easy", "--trials", "1", "--seed", "1001")
    assert p.returncode == 0, p.stdout + p.stderr
    (row,) = default_rows(tmp_path / "logs")
    assert row["outcome"] == "success", row["failure_reason"]
    assert any(c["go"] for c in model.log)  # the driver was commanded as well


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
