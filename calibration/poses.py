"""Calibration poses: where the arm takes the board (eye-to-hand) so the camera sees it from many angles.

The board is carried one of two ways (`MOUNTS`): "front", held in front of the fingers, printed side away
from the hand, its centre 0.06 m out along the TCP's z (the hand hides behind it: for a camera near the
arm's height); or "pinched", gripped by its top edge between the fingers and hanging below them, facing
along the fingers' closing axis (the tool keeps pointing down, as the [safety] tilt limit wants, while the
board faces a camera that looks down at the table from far away, as in the paper's 0.7 m cell). Poses are
drawn around a point on the camera's axis with the board turned towards the camera, tilted up to +-30 deg
about two axes and turned up to +-45 deg about the view axis, and kept only where the arm may go, the whole
board is inside the image and clear of the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from targo.calibration.board import BoardSpec
from targo.core.geometry import invert, look_at, pose, transform_points

MOUNTS = ("front", "pinched")
# how far along the camera's axis the board's centre is drawn, nearest first: a nearer board is larger in
# the image; a far camera needs a far band
DISTANCE_BANDS = ((0.40, 0.55), (0.55, 0.75), (0.75, 0.95), (0.95, 1.15))


def T_tcp_board(
    spec: BoardSpec, mount: str = "front", finger_depth: float = 0.05, standoff: float = 0.06
) -> np.ndarray:
    """Board frame in the TCP frame. front: board x = TCP x, board y = -TCP y, board z = -TCP z (facing out),
    the centre `standoff` beyond the TCP. pinched: the board's plane is the fingers' (TCP x-z), its margin
    between the fingertips (`finger_depth` beyond the TCP), hanging along +TCP z (board y), its printed side
    facing +TCP y."""
    if mount == "front":
        R = np.diag([1.0, -1.0, -1.0])
        return pose(R, np.array([0.0, 0.0, standoff]) - R @ spec.centre)
    if mount != "pinched":
        raise ValueError(f"unknown board mount {mount!r} (known: {', '.join(MOUNTS)})")
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # columns: board x, y, z in the TCP frame
    # the board's top margin between the fingers: its first squares' edge (board y = 0) at the fingertips,
    # its centre line on the TCP's axis
    return pose(R, np.array([-spec.centre[0], 0.0, finger_depth]))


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
    with random tilts and turn. The nudges grow with the distance (0.40-0.55 m: +-4 cm across, +-3 cm up)."""
    views = []
    scale = max(1.0, (distance[0] + distance[1]) / 2 / 0.475)
    for _ in range(n):
        d = rng.uniform(*distance)
        centre = np.array([rng.uniform(-0.04, 0.04) * scale, (rng.uniform(-0.03, 0.03) - lift) * scale, d])
        R = Rotation.from_euler(
            "xyz",
            [rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-yaw_deg, yaw_deg)],
            degrees=True,
        )
        views.append((R.as_matrix(), centre))
    return views


@dataclass(frozen=True)
class BoardLimits:
    """Where a board pose must lie besides the arm's limits: inside the image (`K`, `size`: width, height
    in pixels, `margin_px` clear of its edges) and above the table (its lowest corner `clearance` m over
    `table_z`, base frame)."""

    K: np.ndarray
    size: tuple[int, int]
    table_z: float
    margin_px: float = 10.0
    clearance: float = 0.02

    def why_not(self, spec: BoardSpec, T_cam_board: np.ndarray, T_base_cam: np.ndarray) -> str:
        corners = np.array(
            [
                [x, y, 0.0]
                for x in (-spec.margin, spec.width - spec.margin)
                for y in (-spec.margin, spec.height - spec.margin)
            ]
        )
        cam = transform_points(T_cam_board, corners)
        if np.any(cam[:, 2] <= 0.05):
            return "board behind or at the camera"
        uv = (self.K @ (cam / cam[:, 2:3]).T).T[:, :2]
        w, h = self.size
        if (
            np.any(uv < self.margin_px)
            or np.any(uv[:, 0] > w - self.margin_px)
            or np.any(uv[:, 1] > h - self.margin_px)
        ):
            return "board not wholly in the camera's view"
        low = float(transform_points(T_base_cam, cam)[:, 2].min())
        if low < self.table_z + self.clearance:
            return f"board's lowest corner {low - self.table_z:.3f} m above the table (needs {self.clearance:g})"
        return ""


def calibration_poses(
    spec: BoardSpec,
    T_base_cam_guess: np.ndarray,
    why_unreachable,
    n: int = 15,
    seed: int = 0,
    max_draws: int = 400,
    refusals: list[str] | None = None,
    mount: str = "front",
    distance: tuple[float, float] = DISTANCE_BANDS[0],
    finger_depth: float = 0.05,
    limits: BoardLimits | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to `n` (T_base_tcp, expected T_cam_board) pairs the arm can reach, from a rough camera pose.

    `why_unreachable(T_base_tcp) -> str` is the arm's check behind the motion limits ("" when it may go);
    `limits` the image's and the table's; each refusal is added to `refusals` as "pose K: why". Raises
    nothing: the caller decides whether the count is enough.
    """
    rng = np.random.default_rng(seed)
    T_tb = T_tcp_board(spec, mount, finger_depth)
    out = []
    for k, (R, centre) in enumerate(board_views(rng, max_draws, distance)):
        T_cam_board = pose(R, centre - R @ spec.centre)
        T_base_tcp = T_base_cam_guess @ T_cam_board @ invert(T_tb)
        why = limits.why_not(spec, T_cam_board, T_base_cam_guess) if limits is not None else ""
        why = why or why_unreachable(T_base_tcp)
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
