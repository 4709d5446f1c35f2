"""Calibration poses: where the arm takes the board (eye-to-hand) so the camera sees it from many angles.

The board is held in front of the fingers, printed side away from the hand; T_tcp_board puts its centre
0.06 m out along the TCP's z axis, so the hand hides behind it. Poses are drawn around a point in front of
the camera with the board turned towards the camera, tilted up to +-30 deg about two axes and turned up to
+-45 deg about the view axis, and kept only where the arm can reach them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from targo.calibration.board import BoardSpec
from targo.core.geometry import invert, look_at, pose


def T_tcp_board(spec: BoardSpec, standoff: float = 0.06) -> np.ndarray:
    """Board frame in the TCP frame: board x = TCP x, board y = -TCP y, board z = -TCP z (facing out)."""
    R = np.diag([1.0, -1.0, -1.0])
    return pose(R, np.array([0.0, 0.0, standoff]) - R @ spec.centre)


def board_views(
    rng: np.random.Generator,
    n: int,
    distance=(0.40, 0.55),
    tilt_deg: float = 30.0,
    yaw_deg: float = 45.0,
    lift: float = 0.06,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Candidate board poses in the camera frame as (rotation, centre of the board): the centre `distance` m
    along the view axis, nudged up the image by `lift` (keeping the board off the table), facing the camera
    with random tilts and turn."""
    views = []
    for _ in range(n):
        d = rng.uniform(*distance)
        centre = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03) - lift, d])
        R = Rotation.from_euler(
            "xyz",
            [rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-yaw_deg, yaw_deg)],
            degrees=True,
        )
        views.append((R.as_matrix(), centre))
    return views


def calibration_poses(
    spec: BoardSpec,
    T_base_cam_guess: np.ndarray,
    why_unreachable,
    n: int = 15,
    seed: int = 0,
    max_draws: int = 400,
    refusals: list[str] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to `n` (T_base_tcp, expected T_cam_board) pairs the arm can reach, from a rough camera pose.

    `why_unreachable(T_base_tcp) -> str` is the arm's check behind the motion limits ("" when it may go);
    each refusal is added to `refusals` as "pose K: why". Raises nothing: the caller decides whether the
    count is enough.
    """
    rng = np.random.default_rng(seed)
    T_tb = T_tcp_board(spec)
    out = []
    for k, (R, centre) in enumerate(board_views(rng, max_draws)):
        T_cam_board = pose(R, centre - R @ spec.centre)
        T_base_tcp = T_base_cam_guess @ T_cam_board @ invert(T_tb)
        why = why_unreachable(T_base_tcp)
        if not why:
            out.append((T_base_tcp, T_cam_board))
            if len(out) >= n:
                break
        elif refusals is not None:
            refusals.append(f"pose {k + 1}: {why}")
    return out


def board_on_table(spec: BoardSpec, centre_base: np.ndarray) -> np.ndarray:
    """T_base_board of a board lying printed side up with its centre at `centre_base`: x along base x,
    y along -base y, z (into the board) pointing down."""
    R = np.diag([1.0, -1.0, -1.0])
    return pose(R, np.asarray(centre_base, float) - R @ spec.centre)


def eye_in_hand_poses(
    spec: BoardSpec,
    T_base_board: np.ndarray,
    T_tcp_cam_guess: np.ndarray,
    why_unreachable,
    n: int = 15,
    seed: int = 0,
    distance=(0.30, 0.42),
    tilt_deg: float = 30.0,
    roll_deg: float = 45.0,
    max_draws: int = 400,
    refusals: list[str] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to `n` (T_base_tcp, expected T_cam_board) pairs that look down at a board on the table from up to
    `tilt_deg` off vertical, turned up to `roll_deg` about the view axis, and that the arm can reach
    (`why_unreachable` as in `calibration_poses`)."""

    rng = np.random.default_rng(seed)
    centre = T_base_board[:3, :3] @ spec.centre + T_base_board[:3, 3]
    out = []
    for k in range(max_draws):
        theta, phi = np.radians(rng.uniform(0, tilt_deg)), rng.uniform(0, 2 * np.pi)
        eye = centre + rng.uniform(*distance) * np.array(
            [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
        )
        aim = centre + np.append(rng.uniform(-0.02, 0.02, 2), 0.0)
        T_base_cam = look_at(eye, aim, up=(0.0, 1.0, 0.0)) @ pose(
            Rotation.from_euler("z", rng.uniform(-roll_deg, roll_deg), degrees=True)
        )
        T_base_tcp = T_base_cam @ invert(T_tcp_cam_guess)
        why = why_unreachable(T_base_tcp)
        if not why:
            out.append((T_base_tcp, invert(T_base_cam) @ T_base_board))
            if len(out) >= n:
                break
        elif refusals is not None:
            refusals.append(f"pose {k + 1}: {why}")
    return out
