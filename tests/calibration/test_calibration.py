"""Calibration in the simulated cell: poses, detection on rendered boards, the CLI, files and errors."""

import json

import cv2
import numpy as np
import pytest
from conftest import targo

from targo.calibration.board import BoardError, BoardSpec, detect
from targo.calibration.files import CalibrationFileError, read_calibration
from targo.calibration.handeye import check_views
from targo.calibration.poses import T_tcp_board, calibration_poses
from targo.core.errors import UnknownNameError
from targo.core.geometry import rotation_angle


def test_poses_are_reachable_and_rotationally_diverse(sim_cell):
    sim_cell.sim.reset(seed=0)
    spec = BoardSpec()
    poses = calibration_poses(spec, sim_cell.T_base_cam, sim_cell.arm.why_unreachable, n=15, seed=0)
    assert len(poses) == 15
    for T, _ in poses:
        assert sim_cell.arm.reachable(T)
    Ts = [T for T, _ in poses]
    check_views(Ts)  # not too few, rotation axes not parallel
    angles = [np.degrees(rotation_angle(a[:3, :3], b[:3, :3])) for a in Ts for b in Ts]
    assert max(angles) > 30
    # the board faces the camera in every pose: its z axis (into the board) points away from the camera
    for _, T_cam_board in poses:
        assert T_cam_board[2, 2] > 0.5


def test_board_detected_on_a_rendered_image(sim_cell):
    world = sim_cell.sim
    world.reset(seed=0)
    spec = BoardSpec()
    plate = world.add_textured_plate(spec.image(), (spec.width, spec.height), (spec.margin, spec.margin))
    poses = calibration_poses(spec, world.T_base_cam, sim_cell.arm.why_unreachable, n=3, seed=1)
    T_base_tcp = poses[1][0]
    world.set_pose(plate, T_base_tcp @ T_tcp_board(spec))
    gray = cv2.cvtColor(world.render_rgb(), cv2.COLOR_RGB2GRAY)
    det = detect(gray, spec, world.intrinsics.K)
    truth = np.linalg.inv(world.T_base_cam) @ T_base_tcp @ T_tcp_board(spec)
    assert len(det.ids) >= 12 and det.reprojection_px < 0.5
    assert np.linalg.norm(det.T_cam_board[:3, 3] - truth[:3, 3]) < 0.003
    assert np.degrees(rotation_angle(det.T_cam_board[:3, :3], truth[:3, :3])) < 0.5
    world.p.removeBody(plate)
    with pytest.raises(BoardError, match="not visible"):
        detect(cv2.cvtColor(world.render_rgb(), cv2.COLOR_RGB2GRAY), spec, world.intrinsics.K)


def test_calibrate_in_the_sim_then_offline_then_use_it(tmp_path):
    out = tmp_path / "cell.json"
    run = targo("calibrate", "--out", out, "--poses", "12", "--seed", "3")
    assert run.returncode == 0, run.stderr
    # not a terminal: a progress line per pose on stderr, not silence
    assert [ln.split(" (")[0] for ln in run.stderr.splitlines() if ln.startswith("targo: calibration poses")] == [
        f"targo: calibration poses {i}/12" for i in range(1, 13)
    ]
    doc = read_calibration(out)
    assert doc["mode"] == "eye-to-hand" and doc["transform_name"] == "T_base_cam"
    assert {m["method"] for m in doc["methods"]} == {"TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS", "SHAH", "LI"}
    best = min((m for m in doc["methods"] if m["ok"]), key=lambda m: m["reprojection_px"])
    assert doc["method"] == best["method"]
    gt = doc["ground_truth_error"]
    assert gt["translation_mm"] < 3.0 and gt["rotation_deg"] < 0.3  # a loose bound; the benchmark has the figures
    assert len(doc["samples"]) >= 10 and doc["intrinsics"]["width"] == 640
    samples = tmp_path / "cell_samples"
    assert (samples / "samples.json").exists() and list(samples.glob("view_*.png"))
    redo = targo("calibrate", "--from-samples", samples, "--out", tmp_path / "re.json")
    assert redo.returncode == 0, redo.stderr
    re_doc = read_calibration(tmp_path / "re.json")
    assert np.allclose(re_doc["transform"], doc["transform"], atol=1e-6)
    trial = targo("run-trial", "--calibration", out, "--logs", tmp_path / "logs", "--seed", "5", "--no-record")
    assert trial.returncode == 0, trial.stderr
    assert not (tmp_path / "logs" / "default" / "recordings").exists()  # --no-record: not even the folder
    import csv

    with open(tmp_path / "logs" / "default" / "trials.csv", newline="") as f:
        assert list(csv.DictReader(f))[0]["calibration"] == str(out)

    ok = targo("calibrate", "--check", out)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["passed"] is True
    assert json.loads((tmp_path / "cell.check.json").read_text())["passed"] is True
    shifted = dict(doc)
    T = np.asarray(doc["transform"])
    T[0, 3] += 0.02  # a camera 2 cm off
    shifted["transform"] = T.tolist()
    (tmp_path / "shifted.json").write_text(json.dumps(shifted))
    bad = targo("calibrate", "--check", tmp_path / "shifted.json")
    assert bad.returncode == 4
    report = json.loads(bad.stdout)
    assert report["passed"] is False and report["reprojection_px"] > 2.0


def test_board_command_writes_a_detectable_board(tmp_path):
    out = tmp_path / "board.png"
    p = targo("calibrate", "board", "--out", out, "--dpi", "150")
    assert p.returncode == 0 and "170.0 x 230.0 mm" in p.stdout
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    px_per_m = 150 / 0.0254
    assert img.shape == (round(0.23 * px_per_m), round(0.17 * px_per_m))
    K = np.array([[1000.0, 0, img.shape[1] / 2], [0, 1000.0, img.shape[0] / 2], [0, 0, 1]])
    assert len(detect(img, BoardSpec(), K).ids) == 24


def test_calibration_errors(tmp_path):
    with pytest.raises(UnknownNameError):
        BoardSpec(dictionary="DICT_9X9").check()
    bad = targo("calibrate", "board", "--dictionary", "DICT_9X9", "--out", tmp_path / "b.png")
    assert bad.returncode != 0 and "unknown ArUco dictionary" in bad.stderr and not (tmp_path / "b.png").exists()
    missing = targo("calibrate", "--from-samples", tmp_path / "nothing", "--out", tmp_path / "c.json")
    assert missing.returncode != 0 and "samples.json missing" in missing.stderr and not (tmp_path / "c.json").exists()
    (tmp_path / "other.json").write_text(json.dumps({"schema": 7, "kind": "targo-hand-eye"}))
    with pytest.raises(CalibrationFileError, match="schema 1"):
        read_calibration(tmp_path / "other.json")
    wrong = targo("run-trial", "--calibration", tmp_path / "other.json", "--logs", tmp_path / "logs")
    assert wrong.returncode != 0 and "schema 1" in wrong.stderr and len(wrong.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_eye_in_hand_with_a_wrist_camera(tmp_path):
    cfg = tmp_path / "wrist.toml"
    cfg.write_text('[cell]\nname = "wrist-cell"\n[camera]\ntype = "sim-wrist"\n')
    out = tmp_path / "wrist.json"
    run = targo("calibrate", "--cell", cfg, "--mode", "eye-in-hand", "--poses", "10", "--out", out, timeout=600)
    assert run.returncode == 0, run.stderr
    doc = read_calibration(out)
    assert doc["mode"] == "eye-in-hand" and doc["transform_name"] == "T_gripper_cam" and doc["cell"] == "wrist-cell"
    assert doc["ground_truth_error"]["translation_mm"] < 3.0 and doc["ground_truth_error"]["rotation_deg"] < 0.3
    ok = targo("calibrate", "--cell", cfg, "--check", out)
    assert ok.returncode == 0, ok.stderr
    report = json.loads(ok.stdout)
    assert report["mode"] == "eye-in-hand" and report["passed"] and report["views"] >= 3
    assert json.loads((tmp_path / "wrist.check.json").read_text())["passed"] is True
    shifted = dict(
        doc, transform=(np.asarray(doc["transform"]) + np.pad([[0, 0, 0, 0.015]], ((2, 1), (0, 0)))).tolist()
    )
    (tmp_path / "shifted.json").write_text(json.dumps(shifted))  # the camera 1.5 cm off along the TCP's z
    bad = targo("calibrate", "--cell", cfg, "--check", tmp_path / "shifted.json")
    assert bad.returncode == 4 and json.loads(bad.stdout)["passed"] is False
    # the wrong mode for the camera, and trials with a wrist camera, are refused in one line
    wrong = targo("calibrate", "--cell", cfg, "--mode", "eye-to-hand", "--out", tmp_path / "x.json")
    assert wrong.returncode != 0 and "use --mode eye-in-hand" in wrong.stderr and not (tmp_path / "x.json").exists()
    trial = targo("run-trial", "--cell", cfg, "--logs", tmp_path / "logs", "--no-record")
    assert trial.returncode != 0 and "wrist camera" in trial.stderr
    fixed = targo("calibrate", "--mode", "eye-in-hand", "--out", tmp_path / "y.json")
    assert fixed.returncode != 0 and "needs a camera on the wrist" in fixed.stderr


def test_damaged_calibration_files_are_refused(tmp_path):
    """Calibration reproductions: a missing mode, NaN, inf, a reflection, a transform in
    millimetres, a transform that is not numbers: each a one-line refusal, for read_calibration and run-trial."""
    import numpy as np

    good = {
        "schema": 1,
        "kind": "targo-hand-eye",
        "mode": "eye-to-hand",
        "transform": [[0, -1, 0, 0.5], [-1, 0, 0, 0.0], [0, 0, -1, 0.9], [0, 0, 0, 1]],
    }
    (tmp_path / "good.json").write_text(json.dumps(good))
    assert read_calibration(tmp_path / "good.json")["mode"] == "eye-to-hand"
    T = np.array(good["transform"], float)
    cases = {
        "nomode": ({k: v for k, v in good.items() if k != "mode"}, "'mode' is None"),
        "nan": ({**good, "transform": np.where(np.eye(4) > 0, np.nan, T).tolist()}, "not a finite 4x4"),
        "inf": (
            {**good, "transform": np.where(np.arange(16).reshape(4, 4) == 3, np.inf, T).tolist()},
            "not a finite 4x4",
        ),
        "reflect": ({**good, "transform": (T @ np.diag([-1.0, 1, 1, 1])).tolist()}, "not a rigid transform"),
        "mm": (
            {**good, "transform": np.vstack([np.c_[T[:3, :3], T[:3, 3] * 1000], T[3]]).tolist()},
            "a transform in millimetres",
        ),
        "text": ({**good, "transform": "identity"}, "not a 4x4 matrix of numbers"),
        "list": ([good], "not a targo hand-eye calibration"),
    }
    for name, (doc, why) in cases.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))  # NaN and Infinity as Python's json writes them
        with pytest.raises(CalibrationFileError, match=why):
            read_calibration(tmp_path / f"{name}.json")
    p = targo("run-trial", "--calibration", tmp_path / "mm.json", "--logs", tmp_path / "logs")
    assert p.returncode != 0 and "millimetres" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_corrupted_samples_folders_are_one_line_refusals(tmp_path):
    """--from-samples reproductions: each corrupted samples.json is one line, nothing written."""
    import numpy as np

    view = {
        "image": "view_000.png",
        "T_base_gripper": np.eye(4).tolist(),
        "ids": [0, 1, 2, 3],
        "object_points": [[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0], [0.02, 0.02, 0]],
        "image_points": [[300, 200], [320, 200], [300, 220], [320, 220]],
    }
    good = {
        "schema": 1,
        "kind": "targo-hand-eye-samples",
        "mode": "eye-to-hand",
        "intrinsics": {"K": [[540, 0, 320], [0, 540, 240], [0, 0, 1]], "width": 640, "height": 480},
        "board": {},
        "views": [view],
    }
    cases = {
        "k_text": {**good, "intrinsics": {"K": "abc"}},
        "pose_2x2": {**good, "views": [{**view, "T_base_gripper": [[1, 0], [0, 1]]}]},
        "no_points": {**good, "views": [{**view, "object_points": [], "image_points": [], "ids": []}]},
        "mismatch": {**good, "views": [{**view, "image_points": view["image_points"][:3]}]},
        "list": [good],
        "no_intrinsics": {k: v for k, v in good.items() if k != "intrinsics"},
        "no_views": {k: v for k, v in good.items() if k != "views"},
        "nan_pose": {**good, "views": [{**view, "T_base_gripper": np.full((4, 4), np.nan).tolist()}]},
        "bad_mode": {**good, "mode": "sideways"},
    }
    for name, doc in [*cases.items(), ("bytes", None)]:
        folder = tmp_path / name
        folder.mkdir()
        if doc is None:
            (folder / "samples.json").write_bytes(bytes(range(256)) * 4)
        else:
            (folder / "samples.json").write_text(json.dumps(doc))
        p = targo("calibrate", "--from-samples", folder, "--out", tmp_path / f"{name}.json")
        assert p.returncode != 0 and "Traceback" not in p.stderr, (name, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1, (name, p.stderr)
        assert not (tmp_path / f"{name}.json").exists()


def test_refused_calibration_poses_are_named_by_pose_and_limit(tmp_path):
    # a [safety] tool box beyond the workspace, where no pose can show the board to the camera
    cfg = tmp_path / "cell.toml"
    cfg.write_text('[cell]\nname = "far"\n[safety]\nbox_min = [0.8, -1.0, 0.0]\nbox_max = [1.5, 1.0, 1.0]\n')
    p = targo("calibrate", "--cell", cfg, "--yes", "--out", tmp_path / "c.json")
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    # every way of holding the board and every distance band from the camera tried, 400 draws each
    assert "only 0 calibration poses are reachable by the arm (3200 refused; " in line
    assert "e.g. pose 1 (front, 0.40-0.55 m): TCP [" in line or "e.g. pose 2 (front, 0.40-0.55 m): TCP [" in line
    assert "outside the [safety] tool box [0.8, -1.0, 0.0]..[1.5, 1.0, 1.0]" in line
    assert not (tmp_path / "c.json").exists()
