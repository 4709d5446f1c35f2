"""examples/: every cell config loads, and each runs what can run here (the sim cells grasp, the replay cell
dry-runs against the Robotiq emulator, the real UR cell's driver tables check)."""

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, TARGO, targo

from targo.drivers.emulators import free_port
from targo.drivers.robotiq import RobotiqOptions
from targo.protocols.cell_config import load_config

EXAMPLES = REPO / "examples"


def _row(logs: Path, protocol: str) -> dict:
    with open(logs / protocol / "trials.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    return row


def test_every_example_loads():
    names = sorted(p.name for p in EXAMPLES.glob("*.toml"))
    assert names == ["lab-ur5.toml", "replay-0.7.toml", "sim-0.7.toml", "sim.toml"]
    for p in EXAMPLES.glob("*.toml"):
        load_config(p)  # every section typed, each driver table against its driver's Options
    assert load_config(EXAMPLES / "sim-0.7.toml").workspace.size == 0.7
    ur = load_config(EXAMPLES / "lab-ur5.toml")
    assert not ur.is_sim and ur.perception.frames == 5 and ur.arm.type == "ur-rtde"
    assert isinstance(ur.gripper.options, RobotiqOptions)  # the driver gets its typed options, not the table


@pytest.mark.parametrize("example, size", [("sim.toml", 0.3), ("sim-0.7.toml", 0.7)])
def test_the_sim_examples_run_a_trial(tmp_path, example, size):
    p = targo(
        "run-trial",
        "--cell",
        EXAMPLES / example,
        "--level",
        "easy",
        "--seed",
        "2",
        "--logs",
        tmp_path,
        "--json",
        "--protocol",
        "ex",
    )
    assert p.returncode == 0, p.stderr
    assert p.stderr.startswith("planner: targo-net (")  # the default planner, named first
    row = _row(tmp_path, "ex")
    assert row["planner"] == "targo-net" and row["outcome"] in ("success", "failure"), row
    xyz = json.loads(row["grasp_pose"])[:3] if row["grasp_pose"] else None
    if xyz:
        assert all(0.0 <= v <= size for v in xyz[:2])


def test_the_replay_examples_calibration_is_reproduced_from_its_samples(tmp_path):
    """calibration.json is what `targo calibrate` found in the 0.7 m sim with the UR5e (the
    `scripts/make_replay_example.py` run); re-solving its kept detections gives the same transform, and the
    file's error against the camera the frames were rendered from is inside the 2 mm / 0.3 deg aim."""
    shipped = json.loads((EXAMPLES / "replay-0.7" / "calibration.json").read_text())
    p = targo(
        "calibrate", "--from-samples", EXAMPLES / "replay-0.7" / "calibration_samples", "--out", tmp_path / "c.json"
    )
    assert p.returncode == 0, p.stderr
    again = json.loads((tmp_path / "c.json").read_text())
    assert np.allclose(again["transform"], shipped["transform"], atol=1e-9)
    assert again["method"] == shipped["method"]
    err = shipped["ground_truth_error"]
    assert err["translation_mm"] < 2.0 and err["rotation_deg"] < 0.3


def test_the_replay_example_dry_runs_with_targo_net_against_the_gripper_emulator(tmp_path, rerun_env):
    """The paper's 0.7 m cell rehearsed: recorded frames, the Robotiq emulator over Modbus TCP, the
    kinematic arm; TARGO-Net plans on the prompted target, every motion is checked and recorded, none sent."""
    scene = json.loads((EXAMPLES / "replay-0.7" / "scene.json").read_text())
    port = free_port()
    text = (EXAMPLES / "replay-0.7.toml").read_text()
    assert "port = 5020" in text
    cfg = tmp_path / "replay-0.7.toml"  # the same cell on a free port, its files where they are
    cfg.write_text(text.replace("port = 5020", f"port = {port}").replace('"replay-0.7/', f'"{EXAMPLES}/replay-0.7/'))
    emu = subprocess.Popen(
        [*TARGO, "drivers", "emulate", "robotiq-2f", "--port", str(port)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert "serving robotiq-2f" in emu.stdout.readline()
        x, y = scene["click"]
        p = subprocess.run(
            [*TARGO, "run-trial", "--cell", cfg, "--dry-run", "--logs", tmp_path / "logs", "--protocol", "rehearsal"],
            input=f"{','.join(scene['objects'])}\n{scene['target']}\n\n{x},{y}\ny\n",
            capture_output=True,
            text=True,
            env=rerun_env,
            timeout=300,
        )
    finally:
        emu.terminate()
        emu.wait(10)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "planner: targo-net (" in p.stdout and "nothing moved" in p.stdout
    row = _row(tmp_path / "logs", "rehearsal-dry-run")
    assert row["outcome"] == "dry-run" and row["planner"] == "targo-net" and row["target"] == scene["target"], row
    assert 0.0 < float(row["grasp_width"]) <= 0.08
    xyz = json.loads(row["grasp_pose"])[:3]
    assert np.linalg.norm(np.subtract(xyz[:2], scene["target_centre_task"][:2])) < 0.05, (xyz, scene)
    rrd = tmp_path / "logs" / "rehearsal-dry-run" / row["recording"]
    assert rrd.stat().st_size > 10_000
