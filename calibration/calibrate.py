"""`targo calibrate` as library calls: capture and solve on a cell, re-solve from saved samples, check a file."""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from targo.calibration.board import BoardSpec
from targo.calibration.capture import Sample, capture_samples
from targo.calibration.handeye import CalibrationError, Solution, score, solve
from targo.calibration.poses import (
    DISTANCE_BANDS,
    MOUNTS,
    BoardLimits,
    T_tcp_board,
    board_on_table,
    calibration_poses,
    eye_in_hand_poses,
)
from targo.core.geometry import look_at, pose, rotation_angle
from targo.core.options import check_vector3, option
from targo.drivers.sim.panda import T_TCP_WRIST_CAM

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class CalibrationSection:
    """[calibration]: the cell's board and the rough guesses the pose generator aims from (real cells)."""

    camera_guess: list[float] | None = option(None, "eye-to-hand: camera position, base frame, m")
    wrist_camera_offset: list[float] | None = option(None, "eye-in-hand: camera position in the TCP frame, m")
    board_position: list[float] | None = option(
        None, "eye-in-hand: board centre on the table, base frame, m (default: the workspace centre)"
    )
    board_square: float = option(
        BoardSpec.square_length, "the cell's ChArUco board: square side, m", min=0.005, max=0.2
    )
    board_marker: float = option(BoardSpec.marker_length, "its marker side, m", min=0.004, max=0.2)

    def __post_init__(self) -> None:
        for name in ("camera_guess", "wrist_camera_offset", "board_position"):
            check_vector3(name, getattr(self, name))


@dataclass
class CalibrationRun:
    solution: Solution
    samples: list
    rejected: list[str]
    poses_planned: int
    ground_truth_error: dict | None


@contextmanager
def _calibration_capture(cell):
    """Colour supersampled while calibrating where the camera can (the sim); the arm goes home afterwards."""
    cell.gripper.activate()
    cell.camera.rgb_supersample = 2
    try:
        yield
    finally:
        cell.camera.rgb_supersample = 1
        cell.arm.home()


def ground_truth_error(T_est: np.ndarray, T_true: np.ndarray) -> dict:
    return {
        "translation_mm": float(1000 * np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
        "rotation_deg": float(np.degrees(rotation_angle(T_est[:3, :3], T_true[:3, :3]))),
    }


@dataclass
class CalibrationPlan:
    """Where the arm will go, and what a person must set up first on a real cell."""

    mode: str
    poses: list  # (T_base_tcp, expected T_cam_board)
    T_base_board: np.ndarray | None  # eye-in-hand: the board on the table
    setup: str  # what to do before the arm moves
    T_tcp_board: np.ndarray | None = None  # eye-to-hand: the board on the gripper, as planned


def plan_calibration(
    cell,
    spec: BoardSpec,
    mode: str,
    n_poses: int,
    seed: int,
    guesses: CalibrationSection | None = None,
    T_calibrated: np.ndarray | None = None,
) -> CalibrationPlan:
    """Reachable board poses with rotation diversity, aimed from the best camera pose known.

    Eye-to-hand aims from `T_calibrated`, else the cell's camera pose, else `[calibration] camera_guess` (the
    camera looking at the workspace centre). Eye-in-hand looks down at a board at `board_position` (default:
    the workspace centre on the table) through `T_calibrated`, else `wrist_camera_offset`, else the sim mount.
    """

    if mode not in ("eye-to-hand", "eye-in-hand"):
        raise CalibrationError(f"unknown --mode {mode!r} (known: eye-to-hand, eye-in-hand)")
    if n_poses < 3:
        raise CalibrationError("at least 3 calibration poses are needed (15 recommended)")
    spec.check()
    guesses = guesses or CalibrationSection()
    refusals: list[str] = []
    ws = cell.workspace
    table_centre = (ws.T_base_task @ [ws.size / 2, ws.size / 2, ws.table_z + 0.001, 1.0])[:3]
    wrist = cell.camera.mount == "wrist"
    if mode == "eye-in-hand":
        if not wrist:
            raise CalibrationError(
                'eye-in-hand needs a camera on the wrist (the sim\'s is [camera] type = "sim-wrist")'
            )
        poses, T_base_board, setup = _eye_in_hand_plan(
            cell, spec, guesses, T_calibrated, table_centre, n_poses, seed, refusals
        )
        T_tb = None
    else:
        if wrist:
            raise CalibrationError("this cell's camera is on the wrist: use --mode eye-in-hand")
        T_base_board = None
        poses, setup, T_tb = _eye_to_hand_plan(cell, spec, guesses, T_calibrated, table_centre, n_poses, seed, refusals)
    if len(poses) < 3:
        raise CalibrationError(
            f"only {len(poses)} calibration poses are reachable by the arm ({len(refusals)} refused; "
            f"{summarise_refusals(refusals)})"
        )
    return CalibrationPlan(mode, poses, T_base_board, setup, T_tb)


def _eye_in_hand_plan(
    cell, spec: BoardSpec, guesses, T_calibrated, table_centre, n: int, seed: int, refusals: list[str]
):
    """(poses, the board on the table, what to set up): looking down at the board through the wrist camera's
    calibrated mount, else `wrist_camera_offset`, else the sim mount."""
    T_tcp_cam = T_calibrated
    if T_tcp_cam is None:
        offset = guesses.wrist_camera_offset
        T_tcp_cam = pose(translation=offset) if offset is not None else T_TCP_WRIST_CAM
    centre = np.asarray(guesses.board_position) if guesses.board_position is not None else table_centre
    T_base_board = board_on_table(spec, centre)
    poses = eye_in_hand_poses(
        spec, T_base_board, T_tcp_cam, cell.arm.why_unreachable, n=n, seed=seed, refusals=refusals
    )
    setup = (
        f"lay the {spec.squares_x}x{spec.squares_y} board flat, printed side up, its centre at "
        f"{np.round(T_base_board[:3, :3] @ spec.centre + T_base_board[:3, 3], 3).tolist()} (base frame), "
        "and clear the table around it"
    )
    return poses, T_base_board, setup


def _eye_to_hand_plan(
    cell, spec: BoardSpec, guesses, T_calibrated, table_centre, n: int, seed: int, refusals: list[str]
):
    """(poses, what to set up, the board on the gripper): aimed from the calibrated camera pose, else the
    cell's, else `[calibration] camera_guess`."""
    guess = T_calibrated if T_calibrated is not None else cell.T_base_cam
    if guess is None:
        if guesses.camera_guess is None:
            raise CalibrationError(
                "the arm needs to know roughly where the camera is: set [calibration] "
                "camera_guess = [x, y, z] (metres, base frame) in the cell config"
            )
        guess = look_at(guesses.camera_guess, table_centre)
    mount, band, poses = _eye_to_hand_poses(cell, spec, guess, n, seed, refusals)
    T_tb = T_tcp_board(spec, mount, cell.gripper.geometry.finger_depth)
    board = f"the {spec.squares_x}x{spec.squares_y} board"
    held = (
        f"mount {board} rigidly on the gripper, printed side out, its centre about 6 cm in front of the fingertips"
        if mount == "front"
        else f"close the gripper on {board}'s top margin, the board hanging below the fingers, its squares "
        "starting at the fingertips, printed side facing along the fingers' closing axis"
    )
    setup = f"{held}; the board will be {band[0]:.2f}-{band[1]:.2f} m from the camera: clear the space between arm and camera"
    return poses, setup, T_tb


def _eye_to_hand_poses(cell, spec: BoardSpec, guess: np.ndarray, n: int, seed: int, refusals: list[str]):
    """(mount, distance band, poses): the first way of holding the board and the nearest band from the camera
    that give `n` poses inside the arm's reach, the [safety] limits, the image and above the table; else the
    one that gives the most (every refusal collected, labelled with its mount and band)."""
    intr = cell.camera.intrinsics
    ws = cell.workspace
    table_z = float((ws.T_base_task @ [0.0, 0.0, ws.table_z, 1.0])[2])
    limits = BoardLimits(intr.K, (intr.width, intr.height), table_z)
    fd = cell.gripper.geometry.finger_depth
    best: tuple[str, tuple[float, float], list] = (MOUNTS[0], DISTANCE_BANDS[0], [])
    for mount in MOUNTS:
        for band in DISTANCE_BANDS:
            tried: list[str] = []
            poses = calibration_poses(
                spec,
                guess,
                cell.arm.why_unreachable,
                n,
                seed,
                refusals=tried,
                mount=mount,
                distance=band,
                finger_depth=fd,
                limits=limits,
            )
            refusals += [r.replace(": ", f" ({mount}, {band[0]:.2f}-{band[1]:.2f} m): ", 1) for r in tried]
            if len(poses) >= n:
                _warn_small_board(spec, intr.fx, band)
                return mount, band, poses
            if len(poses) > len(best[2]):
                best = (mount, band, poses)
    return best


def _warn_small_board(spec: BoardSpec, fx: float, band: tuple[float, float], min_px: float = 25.0) -> None:
    """A board whose squares are small in the image calibrates worse (in the 0.7 m sim, 10 mm off with 30 mm
    squares at 0.75-0.95 m, under 1.2 mm with 60 mm ones at 0.95-1.15 m): say so before anything moves."""
    px = fx * spec.square_length / ((band[0] + band[1]) / 2)
    if px < min_px:
        log.warning(
            "the board's squares will be about %.0f px in the image (%.2f-%.2f m from the camera): a board with "
            "larger squares calibrates better in this layout ([calibration] board_square = %.3f or more)",
            px,
            band[0],
            band[1],
            min_px * (band[0] + band[1]) / 2 / fx,
        )


def summarise_refusals(refusals: list[str], examples: int = 2) -> str:
    """The limits that refused the most candidate poses, each with a count and its first pose:
    "12 x tool tilted 95 deg from straight down (limit 90), e.g. pose 3: ...". The limit is the reason up to its
    first number-free clause, so poses refused by the same limit are counted together."""
    import re

    groups: dict[str, list[str]] = {}
    for r in refusals:
        why = r.split(": ", 1)[1]
        key = re.sub(r"-?\d+(\.\d+)?", "#", why.split(";")[0])
        groups.setdefault(key, []).append(r)
    ranked = sorted(groups.values(), key=len, reverse=True)[:examples]
    return "; ".join(f"{len(g)} x, e.g. {g[0]}" for g in ranked) or "none drawn"


def confirm_motion(cell, plan: CalibrationPlan, confirm) -> None:
    """On a real cell nothing moves until a person has set up the board and said yes."""
    if cell.sim is not None:
        return
    if confirm is None or not confirm(
        f"Before the arm moves: {plan.setup}. The arm will visit {len(plan.poses)} poses and return home. Start?"
    ):
        raise CalibrationError("calibration cancelled before any motion")


def calibrate_cell(
    cell,
    spec: BoardSpec,
    mode: str = "eye-to-hand",
    n_poses: int = 15,
    seed: int = 0,
    T_base_cam_guess: np.ndarray | None = None,
    progress=None,
    guesses: CalibrationSection | None = None,
    confirm=None,
) -> CalibrationRun:
    """Plan reachable board poses, capture them, solve with every method and keep the best.

    `confirm(message) -> bool` is asked before a real cell moves; without it a real cell does not move.
    """

    plan = plan_calibration(cell, spec, mode, n_poses, seed, guesses, T_base_cam_guess)
    confirm_motion(cell, plan, confirm)
    with _calibration_capture(cell):
        samples, rejected = capture_samples(
            cell, spec, plan.poses, progress=progress, T_base_board=plan.T_base_board, T_tcp_board=plan.T_tcp_board
        )
    K = cell.camera.intrinsics.K
    if len(samples) < 3:
        raise CalibrationError(
            f"board detected in {len(samples)} of {len(plan.poses)} views; at least 3 are needed"
            + (f" ({rejected[0]})" if rejected else "")
        )
    sol = solve(
        mode,
        [s.T_base_gripper for s in samples],
        [s.T_cam_board for s in samples],
        [s.object_points for s in samples],
        [s.image_points for s in samples],
        K,
    )
    gt = None
    if cell.sim is not None:
        gt = ground_truth_error(sol.best.T, _true_transform(cell, mode))
    return CalibrationRun(sol, samples, rejected, len(plan.poses), gt)


def _true_transform(cell, mode: str) -> np.ndarray:
    return T_TCP_WRIST_CAM if mode == "eye-in-hand" else cell.sim.T_base_cam


def solve_from_samples(doc: dict) -> tuple[Solution, list]:
    """Re-solve from a samples folder's records (board poses re-estimated from the stored corners)."""
    import cv2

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
        samples.append(
            Sample(
                np.asarray(v["T_base_gripper"], float), pose(R, tvec.reshape(3)), np.asarray(v["ids"]), img, obj, rms
            )
        )
    sol = solve(
        doc["mode"],
        [s.T_base_gripper for s in samples],
        [s.T_cam_board for s in samples],
        [s.object_points for s in samples],
        [s.image_points for s in samples],
        K,
    )
    return sol, samples


def check_calibration(
    cell,
    doc: dict,
    n_poses: int = 6,
    seed: int = 1000,
    max_px: float = 2.0,
    max_mm: float = 5.0,
    guesses: CalibrationSection | None = None,
    confirm=None,
) -> dict:
    """Re-verify a calibration file against fresh board views: the residuals of the stored transform.

    The views are new poses (another seed), so a transform that only fits its own samples shows here.
    """

    spec = BoardSpec(**doc["board"])
    T = np.asarray(doc["transform"], float)
    mode = doc["mode"]
    plan = plan_calibration(cell, spec, mode, n_poses, seed, guesses, T)
    confirm_motion(cell, plan, confirm)
    with _calibration_capture(cell):
        samples, rejected = capture_samples(
            cell, spec, plan.poses, T_base_board=plan.T_base_board, T_tcp_board=plan.T_tcp_board
        )
    if len(samples) < 3:
        raise CalibrationError(
            f"board detected in {len(samples)} of {len(plan.poses)} check views; at least 3 are needed"
        )
    mm, deg, px, _ = score(
        mode,
        T,
        [s.T_base_gripper for s in samples],
        [s.T_cam_board for s in samples],
        [s.object_points for s in samples],
        [s.image_points for s in samples],
        cell.camera.intrinsics.K,
    )
    out = {
        "mode": mode,
        "views": len(samples),
        "rejected": rejected,
        "spread_mm": mm,
        "spread_deg": deg,
        "reprojection_px": px,
        "passed": bool(px <= max_px and mm <= max_mm),
        "limits": {"reprojection_px": max_px, "spread_mm": max_mm},
    }
    if cell.sim is not None:
        out["ground_truth_error"] = ground_truth_error(T, _true_transform(cell, mode))
    return out
