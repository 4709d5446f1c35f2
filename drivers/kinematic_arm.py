"""An arm with no hardware behind it, for rehearsals: a UR e-Series model (targo.drivers.ur_kinematics) that
holds its joints where it was last sent. A cell whose arm is not connected yet (recorded frames, a gripper
emulator) plans, checks and records every motion of a trial with it, and nothing anywhere moves; a pose the
real arm could not reach (out of reach, beyond a joint limit, at a singularity, or a straight line that
flips the arm on the way) is refused here as it would be there, naming the joint and the limit."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from targo.core.errors import UnreachableError
from targo.core.geometry import rounded
from targo.core.options import option
from targo.drivers.base import Arm, Motion
from targo.drivers.context import DriverContext
from targo.drivers.ur_kinematics import (
    HOME_JOINTS,
    JOINTS,
    UR_MODELS,
    URModel,
    beyond_limits,
    check_line,
    check_sequence,
    forward,
    solve_tcp,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class KinematicArmOptions:
    model: Literal["ur3e", "ur5e", "ur10e", "ur16e"] = option("ur5e", "the UR whose kinematics it models")
    home_joints: list[float] = option(list(HOME_JOINTS), "6 joint angles, rad, where `home` goes (and the arm starts)")
    wrist_margin_deg: float = option(
        5.0, "refuse wrist 2 within this of 0 or 180 deg (wrist singularity)", min=0.0, max=30.0
    )
    line_step: float = option(0.01, "a straight line is checked every this many metres (and 2 deg)", min=0.001, max=0.1)

    def __post_init__(self) -> None:
        if len(self.home_joints) != 6 or any(abs(q) > 2 * math.pi for q in self.home_joints):
            raise ValueError("home_joints must be 6 joint angles in radians, each within +-2 pi")


class KinematicArm(Arm):
    """type = "kinematic". Options: model (ur3e | ur5e | ur10e | ur16e), home_joints (rad), wrist_margin_deg,
    line_step (m). Moves are instant and touch nothing; the TCP is the flange times the cell's hand's offset
    (`set_tool`)."""

    name = "kinematic"
    Options = KinematicArmOptions

    def __init__(self, options: dict | KinematicArmOptions, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.model: URModel = UR_MODELS[o.model]
        self.home_joints = np.asarray(o.home_joints, float)
        lo, hi = self.model.limits()
        for i, q in enumerate(self.home_joints):
            if not lo[i] <= q <= hi[i]:
                raise UnreachableError(
                    f"{self.name}: home_joints {JOINTS[i]} {math.degrees(q):.1f} deg is beyond the {self.model.name}'s "
                    f"limits [{math.degrees(lo[i]):.0f}, {math.degrees(hi[i]):.0f}] deg"
                )
        self.wrist_margin = math.radians(o.wrist_margin_deg)
        self.line_step = o.line_step
        self.q = self.home_joints.copy()
        self.T_flange_tcp = np.eye(4)

    def set_tool(self, T_flange_tcp: np.ndarray) -> None:
        self.T_flange_tcp = np.asarray(T_flange_tcp, float).copy()

    def connect(self) -> None:
        self._connected = True
        log.info("%s: a %s without hardware: nothing moves", self.name, self.model.name)

    # ------------------------------------------------------------------ kinematics
    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return forward(self.model, q) @ self.T_flange_tcp

    def _solve(self, T_base_tcp: np.ndarray, ref: np.ndarray):
        return solve_tcp(self.model, self.T_flange_tcp, T_base_tcp, ref, self.wrist_margin)

    def why_unreachable(self, T_base_tcp: np.ndarray) -> str:
        """Why the pose cannot be reached from the current joints ("" if it can)."""
        T = np.asarray(T_base_tcp, float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            return "the pose is not a finite 4x4 matrix"
        return self._solve(T, self.q).why

    def check_motions(self, motions: list[Motion]) -> str:
        return check_sequence(self.model, self.T_flange_tcp, self.q, motions, self.home_joints, self.wrist_margin)

    def tcp_pose(self) -> np.ndarray:
        return self.forward_kinematics(self.q)

    def home_pose(self) -> np.ndarray:
        return self.forward_kinematics(self.home_joints)

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        return not self.why_unreachable(T_base_tcp)

    def _refuse(self, T: np.ndarray, why: str) -> UnreachableError:
        return UnreachableError(f"{self.name} ({self.model.name}): {rounded(np.asarray(T)[:3, 3], 3)}: {why}")

    # ------------------------------------------------------------------ motions
    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        """A straight TCP line: the joints solved along it, each step near the last, or refused before moving
        where a step leaves the reach or the limits or would flip the arm."""
        self._require_connected()
        T1 = np.asarray(T_base_tcp, float)
        why = self.why_unreachable(T1)
        if why:
            raise self._refuse(T1, why)
        q, why, path = check_line(self.model, self.T_flange_tcp, self.q, T1, self.wrist_margin, self.line_step)
        if q is None:
            raise self._refuse(T1, why)
        self.q, self.trace = q, path

    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        self._require_connected()
        sol = self._solve(T_base_tcp, self.q)
        if sol.q is None:
            raise self._refuse(np.asarray(T_base_tcp), sol.why)
        self._go_joints(sol.q)

    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None:
        self._require_connected()
        q = np.asarray(q, float)
        if q.shape != (6,) or not np.isfinite(q).all():
            raise UnreachableError(f"{self.name}: a joint target is 6 finite angles, got shape {list(q.shape)}")
        why = beyond_limits(self.model, q)
        if why:
            raise UnreachableError(f"{self.name} ({self.model.name}): {why}")
        self._go_joints(q)

    def _go_joints(self, q: np.ndarray) -> None:
        """Joint-space interpolation; the trace is the TCP along it."""
        steps = int(max(1, math.ceil(np.abs(q - self.q).max() / math.radians(5))))
        self.trace = [self.forward_kinematics(self.q + (q - self.q) * k / steps)[:3, 3] for k in range(1, steps + 1)]
        self.q = q.copy()

    def home(self, speed: float = 0.5) -> None:
        self.move_joint(self.home_joints, speed)

    def stop(self) -> None:
        """Nothing is moving."""
