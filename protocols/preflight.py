"""The pre-flight of `targo drivers check`: beside connecting each driver, what would stop (or spoil) a real
run before its first motion, each as one line that says what to change:

- the calibration: a real cell's file is set, exists, is eye-to-hand, is this cell's and is not too old;
- the SAM weights, when the cell selects targets with SAM;
- the cell's poses: the workspace's corners at grasp height, the container's drop pose and the home pose are
  inside `[safety]` and reachable by the arm (its kinematic model names the joint and the limit);
- the hand: the planner's checkpoint was trained for the cell's gripper.

Failures block a real run; warnings (an old calibration, another hand) are shown and let it go on.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.errors import NotReadyError, TargoError
from targo.core.geometry import pose, rounded
from targo.drivers.cell import Cell
from targo.models.planning.interface import Planner
from targo.models.planning.validation import hand_mismatch
from targo.protocols.cell_config import CellConfig, MotionSection
from targo.protocols.motion_checks import ready_to_move
from targo.protocols.trial import drop_pose

GRASP_HEIGHT = 0.05  # m above the table: where the corners' poses are checked (a low grasp's TCP)


@dataclass(frozen=True)
class Finding:
    check: str  # calibration, sam weights, reach, hand
    ok: bool
    detail: str
    severity: str = "fail"  # or "warn": shown, does not block a run

    def to_dict(self) -> dict:
        return asdict(self)


def check_files(config: CellConfig) -> list[Finding]:
    """The checks that need no driver: the SAM weights."""
    out = []
    name, options = config.segmenter_options()
    if name == "sam":
        path = options.get("checkpoint")
        if not path:
            out.append(
                Finding("sam weights", False, '[perception] segmenter = "sam" needs sam_checkpoint (a local file)')
            )
        elif not Path(path).is_file():
            out.append(
                Finding(
                    "sam weights",
                    False,
                    f"[perception] sam_checkpoint {path} does not exist: put the {options['model']} "
                    'weights there (nothing is downloaded), or set segmenter = "region-grow"',
                )
            )
        else:
            out.append(Finding("sam weights", True, f"{path} ({Path(path).stat().st_size / 1e6:.0f} MB)"))
    return out


def check_calibration(cell: Cell, max_age_days: float) -> list[Finding]:
    """A real cell's calibration as `run-trial` will judge it (`ready_to_move`)."""
    if cell.sim is not None:
        return []
    try:
        warnings = ready_to_move(cell, max_age_days)
    except NotReadyError as e:
        return [Finding("calibration", False, str(e).replace("refusing to move", "cannot move"))]
    out = [Finding("calibration", True, f"{cell.calibration_path} (eye-to-hand)")]
    return out + [Finding("calibration", False, w, "warn") for w in warnings]


def cell_poses(cell: Cell, motion: MotionSection) -> dict[str, np.ndarray]:
    """The poses a trial's motions start from or end at, by name (base frame, tool pointing down): each
    workspace corner at grasp height, the container's drop pose, and home."""
    ws = cell.workspace
    down = Rotation.from_euler("x", np.pi)
    out = {}
    for x, y in ((0.0, 0.0), (ws.size, 0.0), (0.0, ws.size), (ws.size, ws.size)):
        p = ws.T_base_task @ [x, y, ws.table_z + GRASP_HEIGHT, 1.0]
        out[f"workspace corner {rounded(p[:2], 3)}"] = pose(down, p[:3])
    out["container drop"] = drop_pose(cell, motion)
    home = cell.arm.home_pose()
    if home is not None:
        out["home"] = home
    return out


def check_reach(cell: Cell, motion: MotionSection) -> list[Finding]:
    """Each of `cell_poses` inside [safety] and reachable by the arm, or the limit that refuses it."""
    out = []
    for name, T in cell_poses(cell, motion).items():
        why = cell.arm.why_unreachable(T)  # the motion limits first, then the arm's kinematics
        where = rounded(T[:3, 3], 3)
        if why:
            fix = (
                "move it, or widen [safety]"
                if "outside the [safety] tool box" in why or "below the minimum" in why
                else ("move it within the arm's reach ([workspace] origin, [container] center, [arm] home_joints)")
            )
            out.append(Finding("reach", False, f"{name} at {where}: {why}; {fix}"))
        else:
            out.append(Finding("reach", True, f"{name} at {where}"))
    return out


def check_hand(cell: Cell, planner: Planner | None, planner_name: str) -> list[Finding]:
    if planner is None:
        return []
    why = hand_mismatch(planner, cell.gripper.geometry)
    if why:
        return [
            Finding(
                "hand",
                False,
                f"{planner_name}: {why}; train on data of this hand (targo datagen --gripper "
                f"{cell.gripper.geometry.name.split(' (')[0]}) for grasps sized to it",
                "warn",
            )
        ]
    trained = planner.trained_hand()
    detail = f"{planner_name} plans for {cell.gripper.geometry.name}" + (f" (trained for {trained})" if trained else "")
    return [Finding("hand", True, detail)]


def preflight(
    config: CellConfig, cell: Cell | None, planner: Planner | None = None, planner_name: str = ""
) -> list[Finding]:
    """Every pre-flight finding; `cell` is the connected cell (None when a driver did not connect: the checks
    that need it are said to be skipped)."""
    out = check_files(config)
    if cell is None:
        return out + [Finding("reach", False, "skipped: a driver did not connect (see above)")]
    out += check_calibration(cell, config.cell.max_calibration_age_days)
    try:
        out += check_reach(cell, config.motion)
    except TargoError as e:  # a driver that cannot say (its kinematics need the connection it lost)
        out.append(Finding("reach", False, f"could not be checked: {e}"))
    out += check_hand(cell, planner, planner_name)
    return out
