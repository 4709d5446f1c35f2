"""A real cell moves only when every check has passed: calibration present, a person's yes before calibrating."""

import datetime as dt
import json
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import TARGO, targo

from targo.calibration.board import BoardSpec
from targo.calibration.calibrate import calibrate_cell
from targo.calibration.files import write_check
from targo.calibration.handeye import CalibrationError
from targo.core.errors import NotReadyError
from targo.protocols.motion_checks import ready_to_move


def _moves(log: Path) -> list:
    return [json.loads(line)[0] for line in log.read_text().splitlines()] if log.exists() else []


def _calibration(tmp_path: Path, cell="lab-1", age_days=0.0, mode="eye-to-hand") -> Path:
    path = tmp_path / "calib" / "lab-1.json"
    path.parent.mkdir(exist_ok=True)
    made = dt.datetime.now(dt.UTC) - dt.timedelta(days=age_days)
    T = np.eye(4)
    T[:3, 3] = (0.45, -0.75, 0.55)
    path.write_text(
        json.dumps(
            {
                "schema": 1,
                "kind": "targo-hand-eye",
                "mode": mode,
                "transform": T.tolist(),
                "created_at": made.isoformat(timespec="seconds"),
                "cell": cell,
                "intrinsics": {"width": 640, "height": 480, "K": [540.0, 0, 320.0, 0, 540.0, 240.0, 0, 0, 1]},
            }
        )
    )
    return path


def test_run_trial_refuses_to_move_without_a_calibration(real_cell, tmp_path):
    cfg, log, env = real_cell
    p = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", env=env)
    assert p.returncode == 5, p.stderr
    assert "refusing to move cell 'lab-1'" in p.stderr and "calib/lab-1.json does not exist" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert _moves(log) == []  # not even the gripper's activation


def test_ready_to_move_warnings(real_cell, tmp_path):
    from targo.protocols.cell_config import build_cell, load_config

    cfg, log, _ = real_cell
    config = load_config(cfg)
    with build_cell(config) as cell, pytest.raises(NotReadyError, match="does not exist"):
        ready_to_move(cell)
    assert cell.workspace.size == 0.7 and cell.T_base_cam is None
    path = _calibration(tmp_path, age_days=2)
    with build_cell(config) as cell:
        assert ready_to_move(cell, max_age_days=10) == []
        assert np.allclose(cell.T_base_cam[:3, 3], (0.45, -0.75, 0.55)) and cell.calibration_source == str(path)
    _calibration(tmp_path, age_days=40)
    with build_cell(config) as cell:
        (w,) = ready_to_move(cell, max_age_days=10)
        assert "40 days ago (limit 10)" in w
        write_check(path, {"passed": True, "reprojection_px": 0.3, "spread_mm": 0.5})
        assert ready_to_move(cell, max_age_days=10) == []  # a passed check renews it
        write_check(path, {"passed": False, "reprojection_px": 6.0, "spread_mm": 21.0})
        (w1, w2) = ready_to_move(cell, max_age_days=10)
        assert "latest check" in w1 and "failed" in w1 and "6.00 px" in w1 and "40 days ago" in w2
    path.with_name("lab-1.check.json").unlink()
    _calibration(tmp_path, cell="other-cell")
    with build_cell(config) as cell:
        assert any("made on cell 'other-cell'" in w for w in ready_to_move(cell))
    _calibration(tmp_path, mode="eye-in-hand")
    with build_cell(config) as cell, pytest.raises(NotReadyError, match="eye-in-hand"):
        ready_to_move(cell)
    assert _moves(log) == []


def test_calibration_on_a_real_cell_asks_before_moving(real_cell, tmp_path):
    from targo.protocols.cell_config import build_cell, load_config

    cfg, log, env = real_cell
    config = load_config(cfg)
    asked = []
    with build_cell(config) as cell:
        with pytest.raises(CalibrationError, match="cancelled before any motion"):
            calibrate_cell(cell, BoardSpec(), guesses=config.calibration, confirm=lambda m: asked.append(m) or False)
        with pytest.raises(CalibrationError, match="cancelled"):
            calibrate_cell(cell, BoardSpec(), guesses=config.calibration)  # no one to ask: no motion
        with pytest.raises(CalibrationError, match="camera_guess"):
            calibrate_cell(cell, BoardSpec(), guesses={}, confirm=lambda m: True)
    assert "mount the 5x7 board rigidly on the gripper" in asked[0] and "visit 15 poses" in asked[0]
    assert _moves(log) == []
    # the CLI with no terminal to ask on refuses; with --yes it moves (and this camera never sees the board)
    p = targo("calibrate", "--cell", cfg, "--poses", "4", env=env)
    assert p.returncode != 0 and "pass --yes" in p.stderr and _moves(log) == []
    p = targo("calibrate", "--cell", cfg, "--poses", "4", "--yes", env=env, cwd=tmp_path)
    assert p.returncode != 0 and "board detected in 0 of 4 views" in p.stderr
    assert _moves(log).count("move_joint_to") == 4 and _moves(log)[0] == "activate"
    assert not (tmp_path / "calib" / "lab-1.json").exists()


def test_real_cell_config_errors(tmp_path):
    from targo.core.errors import ConfigError
    from targo.protocols.cell_config import load_config

    cfg = tmp_path / "c.toml"
    for text, msg in [
        ('[workspace]\nsize = 5.0\n[arm]\ntype = "x"\n', r"\[workspace\] size: expected from 0.05 to 2"),
        ("[workspace]\norigin = [1, 2]\n", r"\[workspace\]: origin must be a list of 3 numbers"),
        ('[workspace]\norigin = [1, 2, "x"]\n', r'\[workspace\] origin\[2\]: expected a number, got "x"'),
        ("[container]\nhalf_extents = [0.1, 0.1, 0]\n", "half_extents must be positive"),
        ("[calibration]\ncamera = [1, 2, 3]\n", r"\[calibration\]: unknown option\(s\) camera"),
        ("[cell]\nmax_calibration_age_days = 0\n", r"\[cell\] max_calibration_age_days: expected from"),
        ("[perception]\nsam_model = 3\n", r"\[perception\] sam_model: expected a string"),
        ('[cell]\ncalibration = "c.json"\n', "for real cells"),
    ]:
        cfg.write_text(text)
        with pytest.raises(ConfigError, match=msg):
            load_config(cfg)


def _write_replay_cell(tmp_path: Path, frames, T_base_cam, name: str, log: Path, workspace: str = "") -> Path:
    """A non-sim cell.toml beside its recorded frames and an eye-to-hand calibration at T_base_cam: the replay
    camera, the plugin arm and gripper writing to `log`; `workspace` is an optional [workspace] table."""
    from targo.drivers.replay_camera import save_frames

    save_frames(tmp_path / "frames.npz", frames)
    (tmp_path / "calib.json").write_text(
        json.dumps(
            {
                "schema": 1,
                "kind": "targo-hand-eye",
                "mode": "eye-to-hand",
                "transform": np.asarray(T_base_cam).tolist(),
                "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                "cell": name,
                "intrinsics": frames[0].intrinsics.to_dict(),
            }
        )
    )
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(
        f'[cell]\nname = "{name}"\ncalibration = "calib.json"\n{workspace}'
        + textwrap.dedent(f'''
        [camera]
        type = "replay"
        frames = "frames.npz"
        [arm]
        type = "lab-arm"
        log = "{log}"
        [gripper]
        type = "lab-gripper"
        log = "{log}"
    ''')
    )
    return cfg


@pytest.fixture
def replay_cell(real_cell, tmp_path, sim_cell):
    """A non-sim cell: recorded frames (the replay camera), the plugin arm and gripper, a calibration; and
    the pixel an operator clicks for an easy target."""
    from targo.drivers.sim.objects import TEST_OBJECTS
    from targo.models.perception.segmentation import operator_click

    _, log, env = real_cell
    world = sim_cell.sim
    world.reset(seed=11)
    objs = {o.name: o for o in TEST_OBJECTS}
    uids = world.place_packed(
        [objs[n] for n in ("tea_box", "can", "bottle", "duck", "hex_tall")], np.random.default_rng(11)
    )
    frame = sim_cell.camera.capture()
    seg = frame.truth.segmentation
    target = max(uids, key=lambda u: int((seg == u).sum()))  # the most visible object: an easy target
    x, y = operator_click(seg == target)
    cfg = _write_replay_cell(tmp_path, [frame, frame], world.T_base_cam, "lab-2", log)
    world.reset(seed=0)
    return cfg, log, env, (x, y)


def test_a_real_cell_trial_with_the_terminal_operator(replay_cell, tmp_path):
    """run-trial on a non-sim cell with an operator answering on stdin - who confirms the motion, rearranges
    once, then accepts a level mismatch."""
    import csv

    cfg, log, env, (x, y) = replay_cell
    answers = f"yes\ntea_box,can,bottle,duck,hex_tall\ntarget\n\n{x},{y}\n\n{x},{y}\naccept\ny\nn\n1\n"
    p = subprocess.run(
        [*TARGO, "run-trial", "--cell", cfg, "--level", "hard", "--logs", tmp_path / "logs", "--no-record"],
        input=answers,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Rearrange the scene" in p.stdout and "Is the target in the container?" in p.stdout
    assert "The arm will move: tool box" in p.stdout
    # no viewer: the frame is a PNG with a pixel grid, and the run says where
    out = " ".join(p.stdout.split())
    png = tmp_path / "logs" / "default" / "prompts" / "frame-001.png"
    assert f"pixel grid every 50 px: {png}" in out
    import cv2

    image = cv2.imread(str(png))
    assert image.shape == (480, 640, 3) and (image[:, 100] == (0, 255, 255)).all(axis=1).mean() > 0.5
    # the go / stop step shows the mask, the estimate, the grasp and the motion before the arm moves to it;
    # the verdict is asked beside what the gripper detected
    assert "Execute this grasp? [y/N]:" in out and "motion: pre_grasp [" in out
    assert "mask: " in out and "estimated OL" in out and "grasp: score" in out
    assert "The gripper detects" in out
    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["outcome"] == "failure" and row["failure_reason"] == "empty grasp", row
    assert row["occlusion_source"] == "estimate" and row["occlusion_level"] == row["occlusion_estimate"]
    assert float(row["occlusion_estimate"]) < 0.6 and row["level_flag"] == "accepted-mismatch"
    assert row["calibration"] == str(tmp_path / "calib.json") and row["cell"] == "lab-2"
    moves = _moves(log)
    assert moves[0] == "activate" and "grasp" in moves and "move_linear" in moves


def test_a_real_cell_does_not_move_unless_confirmed(replay_cell, tmp_path):
    cfg, log, env, _ = replay_cell
    p = subprocess.run(
        [*TARGO, "run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--no-record"],
        input="no\n",
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode != 0 and "motion not confirmed: nothing moved" in p.stderr
    assert _moves(log) == []


def test_a_dry_run_on_a_real_cell_sends_nothing(replay_cell, tmp_path):
    """--dry-run: the operator sets up and prompts, the trial plans and records; the drivers get no command."""
    import csv

    cfg, log, env, (x, y) = replay_cell
    answers = f"tea_box,can\ntarget\n\n{x},{y}\ny\n"
    p = subprocess.run(
        [*TARGO, "run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--dry-run"],
        input=answers,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    # the real run's motion question, at the same point, answered by the dry run itself
    assert "nothing moved" in p.stdout
    assert "Type yes to start 1 trial(s): yes (answered by the dry run: nothing is sent to the arm)" in " ".join(
        p.stdout.split()
    )
    with open(tmp_path / "logs" / "default-dry-run" / "trials.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["outcome"] == "dry-run" and row["grasp_pose"], row
    assert (tmp_path / "logs" / "default-dry-run" / row["recording"]).stat().st_size > 10_000
    assert not (tmp_path / "logs" / "default").exists()
    assert _moves(log) == []


# the default planner in `make test`, the others among the long cases
@pytest.mark.parametrize(
    "planner",
    [pytest.param("antipodal", marks=pytest.mark.slow), pytest.param("giga", marks=pytest.mark.slow), "targo-net"],
)
def test_a_0_7_m_replay_cell_plans_grasps_the_gripper_can_take(real_cell, tmp_path, planner):
    """The paper's 0.7 m cell: recorded frames of a 0.7 m scene, a dry run. Every planner's grasp opens at
    most the gripper's 8 cm and lies on the clicked target, in the workspace above the table (the learned
    ones on their 0.3 m grid around the target)."""
    import csv

    from targo.core.workspace import Workspace
    from targo.drivers.base import RGBDFrame
    from targo.drivers.sim.objects import catalog
    from targo.drivers.sim.world import SimConfig, SimWorld
    from targo.models.perception.segmentation import operator_click

    _, log, env = real_cell
    ws = Workspace().resized(0.7)
    world = SimWorld(SimConfig(workspace=ws, seed=7))
    try:
        names = ("cube", "can", "puck")
        uids = world.place_packed([catalog()[n] for n in names], np.random.default_rng(7))
        rgb, depth, seg = world.render()
        frame = RGBDFrame(rgb, world.noisy_depth(depth), world.intrinsics, 0.0)
        T_base_cam = world.T_base_cam
        target = max(uids, key=lambda u: int((seg == u).sum()))
        centre = (np.linalg.inv(ws.T_base_task) @ world.object_pose(target))[:3, 3]
    finally:
        world.close()
    x, y = operator_click(seg == target)
    origin = [round(float(v), 6) for v in ws.T_base_task[:3, 3]]
    workspace = f"[workspace]\norigin = {origin}\nsize = 0.7\ntable_z = {ws.table_z}\n"
    cfg = _write_replay_cell(tmp_path, [frame, frame], T_base_cam, "lab-7", log, workspace)
    p = subprocess.run(
        [*TARGO, "run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--dry-run", "--planner", planner],
        input=f"{','.join(names)}\ntarget\n\n{x},{y}\ny\n",
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    with open(tmp_path / "logs" / "default-dry-run" / "trials.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert _moves(log) == []
    assert row["outcome"] == "dry-run", row
    assert 0.0 < float(row["grasp_width"]) <= 0.08
    xyz = json.loads(row["grasp_pose"])[:3]
    assert 0.0 < xyz[0] < 0.7 and 0.0 < xyz[1] < 0.7 and ws.table_z < xyz[2] < 0.7, xyz
    assert np.linalg.norm(np.subtract(xyz[:2], centre[:2])) < 0.05, (xyz, centre)  # on the clicked target
