"""Hand-eye solving against synthetic ground truth, for every OpenCV method and both modes."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from targo.calibration.handeye import HAND_EYE_METHODS, ROBOT_WORLD_METHODS, CalibrationError, check_views, solve
from targo.core.geometry import invert, pose, rotation_angle

K = np.array([[540.0, 0, 320], [0, 540, 240], [0, 0, 1]])


def _board_points():
    return np.array([[i * 0.03, j * 0.03, 0.0] for i in range(1, 5) for j in range(1, 7)])


def _views(mode, n=15, seed=0, noise_px=0.0):
    rng = np.random.default_rng(seed)
    T_base_cam = pose(Rotation.from_euler("xyz", [-120, 2, -3], degrees=True), [0.45, -0.52, 0.35])
    T_gripper_cam = pose(Rotation.from_euler("xyz", [5, -3, 92], degrees=True), [0.03, -0.06, 0.04])
    T_gripper_board = pose(Rotation.from_euler("xyz", [180, 0, 90], degrees=True), [-0.075, -0.105, 0.02])
    T_base_board = pose(Rotation.from_euler("z", 10, degrees=True), [0.40, -0.10, 0.0])
    obj = _board_points()
    Tg, Tc, O, I = [], [], [], []
    while len(Tg) < n:
        R = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True)
        if mode == "eye-to-hand":
            # gripper around a point in front of the camera, board turned to face it
            g = pose(R * Rotation.from_euler("x", 120, degrees=True), [0.45, -0.1, 0.35] + rng.uniform(-0.08, 0.08, 3))
            T_cam_board = invert(T_base_cam) @ g @ T_gripper_board
        else:
            g = pose(R * Rotation.from_euler("x", 180, degrees=True), [0.40, -0.05, 0.45] + rng.uniform(-0.05, 0.05, 3))
            T_cam_board = invert(g @ T_gripper_cam) @ T_base_board
        p = (T_cam_board[:3, :3] @ obj.T).T + T_cam_board[:3, 3]
        if np.any(p[:, 2] <= 0.1):
            continue
        img = (K @ p.T).T
        img = img[:, :2] / img[:, 2:] + rng.normal(0, noise_px, (len(obj), 2))
        Tg.append(g)
        Tc.append(T_cam_board)
        O.append(obj)
        I.append(img)
    truth = T_base_cam if mode == "eye-to-hand" else T_gripper_cam
    return truth, Tg, Tc, O, I


@pytest.mark.parametrize("mode", ["eye-to-hand", "eye-in-hand"])
def test_every_method_recovers_exact_ground_truth(mode):
    truth, Tg, Tc, O, I = _views(mode)
    sol = solve(mode, Tg, Tc, O, I, K)
    assert {r.method for r in sol.results} == set(HAND_EYE_METHODS) | set(ROBOT_WORLD_METHODS)
    for r in sol.results:
        assert r.ok, r.error
        assert np.linalg.norm(r.T[:3, 3] - truth[:3, 3]) < 1e-6, r.method
        assert rotation_angle(r.T[:3, :3], truth[:3, :3]) < 1e-6, r.method
        assert r.spread_mm < 1e-3 and r.reprojection_px < 1e-3


def test_noisy_views_pick_a_consistent_method():
    truth, Tg, Tc, O, I = _views("eye-to-hand", noise_px=0.3)
    # perturb the board poses as a noisy solvePnP would (1 mm, 0.1 deg)
    rng = np.random.default_rng(1)
    Tc = [T @ pose(Rotation.from_rotvec(rng.normal(0, np.radians(0.1), 3)), rng.normal(0, 0.001, 3)) for T in Tc]
    sol = solve("eye-to-hand", Tg, Tc, O, I, K)
    assert sol.best.reprojection_px == min(r.reprojection_px for r in sol.results if r.ok)
    assert np.linalg.norm(sol.best.T[:3, 3] - truth[:3, 3]) < 0.005


def test_degenerate_views_are_refused():
    truth, Tg, Tc, O, I = _views("eye-to-hand", n=5)
    with pytest.raises(CalibrationError, match="at least 3"):
        check_views(Tg[:2])
    pure_translation = [pose(Tg[0][:3, :3], Tg[0][:3, 3] + [0.01 * k, 0, 0]) for k in range(5)]
    with pytest.raises(CalibrationError, match="only by translation"):
        check_views(pure_translation)
    one_axis = [Tg[0] @ pose(Rotation.from_euler("z", 10 * k, degrees=True)) for k in range(5)]
    with pytest.raises(CalibrationError, match="parallel"):
        check_views(one_axis)
    with pytest.raises(CalibrationError, match="unknown mode"):
        solve("eye-on-table", Tg, Tc, O, I, K)
