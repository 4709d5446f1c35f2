"""Collecting calibration samples: move the arm through the poses, capture, detect, keep the good views."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from targo.calibration.board import BoardError, BoardSpec, detect


@dataclass
class Sample:
    """One kept view: where the gripper was, and what the camera saw of the board."""

    T_base_gripper: np.ndarray
    T_cam_board: np.ndarray
    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    reprojection_px: float
    gray: np.ndarray | None = None


def capture_samples(
    cell,
    spec: BoardSpec,
    poses: list,
    max_reprojection_px: float = 1.0,
    min_corners: int = 8,
    speed: float = 0.6,
    progress=None,
    T_base_board: np.ndarray | None = None,
    T_tcp_board: np.ndarray | None = None,
) -> tuple[list[Sample], list[str]]:
    """Visit each (T_base_tcp, _) in `poses`; returns the kept samples and a line per rejected view.

    In the simulated cell the board is a textured plate: carried with the gripper at `T_tcp_board`
    (eye-to-hand, as planned), or lying at `T_base_board` on the table (eye-in-hand).
    """
    import cv2

    plate = None
    if cell.sim is not None:
        plate = cell.sim.add_textured_plate(spec.image(), (spec.width, spec.height), (spec.margin, spec.margin))
        if T_base_board is not None:
            cell.sim.set_pose(plate, T_base_board)
    samples, rejected = [], []
    K = cell.camera.intrinsics.K
    for i, (T_base_tcp, _) in enumerate(poses):
        cell.arm.move_joint_to(T_base_tcp, speed)
        T_base_gripper = cell.arm.tcp_pose()  # where the arm really is, not where it was sent
        if plate is not None and T_base_board is None and T_tcp_board is not None:
            cell.sim.set_pose(plate, T_base_gripper @ T_tcp_board)
        frame = cell.camera.capture()
        gray = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
        try:
            det = detect(gray, spec, K, min_corners=min_corners)
        except BoardError as e:
            rejected.append(f"view {i}: {e}")
        else:
            if det.reprojection_px > max_reprojection_px:
                rejected.append(f"view {i}: reprojection {det.reprojection_px:.2f} px > {max_reprojection_px}")
            else:
                samples.append(
                    Sample(
                        T_base_gripper,
                        det.T_cam_board,
                        det.ids,
                        det.image_points,
                        det.object_points,
                        det.reprojection_px,
                        gray,
                    )
                )
        if progress:
            progress(i)
    if plate is not None:
        cell.sim.remove_body(plate)
    return samples, rejected
