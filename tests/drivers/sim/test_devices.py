"""The sim's devices (targo.drivers.sim.devices) and their fault drills: a camera timeout or dropped frame, a gripper fault or lost link, an arm's protective stop stop the motion; the trial is recorded as aborted with the reason, the rows and recordings before it are kept, the run ends there, and the exit code is non-zero. A bad drill is one line."""

import subprocess

import pytest
from conftest import targo
from scenes import default_rows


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
    rows = default_rows(tmp_path / "logs")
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
