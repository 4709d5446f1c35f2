"""`targo calibrate` as library calls: capture and solve on a cell, re-solve from saved samples, check a file."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from targo.calibration.board import BoardSpec
from targo.calibration.handeye import CalibrationError, Solution, solve
from targo.geometry import rotation_angle


@dataclass
class CalibrationRun:
    solution: Solution
    samples: list
    rejected: list[str]
    poses_planned: int
    ground_truth_error: dict | None


@contextmanager
def _calibration_capture(cell):
    """The sim camera renders colour supersampled while calibrating; the arm goes home afterwards."""
    sim_camera = hasattr(cell.camera, "rgb_supersample")
    if sim_camera:
        cell.camera.rgb_supersample = 2
    try:
        yield
    finally:
        if sim_camera:
            cell.camera.rgb_supersample = 1
        cell.arm.home()


def ground_truth_error(T_est: np.ndarray, T_true: np.ndarray) -> dict:
    return {"translation_mm": float(1000 * np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
            "rotation_deg": float(np.degrees(rotation_angle(T_est[:3, :3], T_true[:3, :3])))}


def calibrate_cell(cell, spec: BoardSpec, mode: str = "eye-to-hand", n_poses: int = 15, seed: int = 0,
                   T_base_cam_guess: np.ndarray | None = None, progress=None) -> CalibrationRun:
    """Plan reachable board poses, capture them, solve with every method and keep the best."""
    from targo.calibration.capture import capture_samples
    from targo.calibration.poses import calibration_poses

    if n_poses < 3:
        raise CalibrationError("at least 3 calibration poses are needed (15 recommended)")
    spec.check()
    T_base_board = None
    wrist = getattr(cell.camera, "mount", "fixed") == "wrist"
    if mode == "eye-in-hand":
        from targo.calibration.poses import board_on_table, eye_in_hand_poses
        from targo.drivers.sim_world import T_TCP_WRIST_CAM

        if cell.sim is None or not wrist:
            raise CalibrationError("eye-in-hand needs a camera on the wrist: [camera] type = \"sim-wrist\" in the sim")
        ws = cell.workspace
        centre = ws.T_base_task @ [ws.size / 2, ws.size / 2, ws.table_z + 0.001, 1.0]
        T_base_board = board_on_table(spec, centre[:3])
        poses = eye_in_hand_poses(spec, T_base_board, T_TCP_WRIST_CAM, cell.arm.reachable, n=n_poses, seed=seed)
    else:
        if wrist:
            raise CalibrationError("this cell's camera is on the wrist: use --mode eye-in-hand")
        guess = cell.T_base_cam if T_base_cam_guess is None else T_base_cam_guess
        poses = calibration_poses(spec, guess, cell.arm.reachable, n=n_poses, seed=seed)
    if len(poses) < 3:
        raise CalibrationError(f"only {len(poses)} calibration poses are reachable by the arm")
    with _calibration_capture(cell):
        samples, rejected = capture_samples(cell, spec, poses, progress=progress, T_base_board=T_base_board)
    K = cell.camera.intrinsics.K
    if len(samples) < 3:
        raise CalibrationError(f"board detected in {len(samples)} of {len(poses)} views; at least 3 are needed"
                               + (f" ({rejected[0]})" if rejected else ""))
    sol = solve(mode, [s.T_base_gripper for s in samples], [s.T_cam_board for s in samples],
                [s.object_points for s in samples], [s.image_points for s in samples], K)
    gt = None
    if cell.sim is not None:
        from targo.drivers.sim_world import T_TCP_WRIST_CAM

        gt = ground_truth_error(sol.best.T, T_TCP_WRIST_CAM if mode == "eye-in-hand" else cell.sim.T_base_cam)
    return CalibrationRun(sol, samples, rejected, len(poses), gt)


def solve_from_samples(doc: dict) -> tuple[Solution, list]:
    """Re-solve from a samples folder's records (board poses re-estimated from the stored corners)."""
    import cv2

    from targo.calibration.capture import Sample
    from targo.geometry import pose

    K = np.asarray(doc["intrinsics"]["K"], float).reshape(3, 3)
    samples = []
    for v in doc["views"]:
        obj = np.asarray(v["object_points"], float)
        img = np.asarray(v["image_points"], float)
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, np.zeros(5))
        if not ok:
            continue
        R, _ = cv2.Rodrigues(rvec)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, np.zeros(5))
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        samples.append(Sample(np.asarray(v["T_base_gripper"], float), pose(R, tvec.reshape(3)),
                              np.asarray(v["ids"]), img, obj, rms))
    sol = solve(doc["mode"], [s.T_base_gripper for s in samples], [s.T_cam_board for s in samples],
                [s.object_points for s in samples], [s.image_points for s in samples], K)
    return sol, samples


def check_calibration(cell, doc: dict, n_poses: int = 6, seed: int = 1000, max_px: float = 2.0,
                      max_mm: float = 5.0) -> dict:
    """Re-verify a calibration file against fresh board views: residuals of the stored transform."""
    from targo.calibration.capture import capture_samples
    from targo.calibration.handeye import score
    from targo.calibration.poses import calibration_poses

    spec = BoardSpec(**doc["board"])
    T = np.asarray(doc["transform"], float)
    mode = doc["mode"]
    if mode != "eye-to-hand":
        raise CalibrationError("only eye-to-hand calibrations can be checked on this cell")
    poses = calibration_poses(spec, T, cell.arm.reachable, n=n_poses, seed=seed)
    with _calibration_capture(cell):
        samples, rejected = capture_samples(cell, spec, poses)
    if len(samples) < 3:
        raise CalibrationError(f"board detected in {len(samples)} of {len(poses)} check views; at least 3 are needed")
    mm, deg, px, _ = score(mode, T, [s.T_base_gripper for s in samples], [s.T_cam_board for s in samples],
                           [s.object_points for s in samples], [s.image_points for s in samples],
                           cell.camera.intrinsics.K)
    out = {"views": len(samples), "rejected": rejected, "spread_mm": mm, "spread_deg": deg, "reprojection_px": px,
           "passed": bool(px <= max_px and mm <= max_mm), "limits": {"reprojection_px": max_px, "spread_mm": max_mm}}
    if cell.sim is not None:
        out["ground_truth_error"] = ground_truth_error(T, cell.sim.T_base_cam)
    return out
