"""Universal Robots arms over RTDE with the ur-rtde package (`pip install 'targo[ur]'`).

A UR pose is [x, y, z, rx, ry, rz]: metres and an axis-angle rotation vector in the base frame. moveL / moveJ
block and return False when the controller stops the motion (a protective or emergency stop); this driver
turns that into ProtectiveStop, a dropped socket into ConnectionLost. Recovery (unlocking a protective stop)
is left to a person at the pendant.

Everything ur-rtde is reached through `interfaces()`, the one seam the tests replace.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.errors import ConfigError, ConnectionLost, DriverError, ProtectiveStop, UnreachableError
from targo.core.options import option
from targo.core.teardown import best_effort, disconnect_all
from targo.drivers.base import Arm, Motion
from targo.drivers.context import DriverContext
from targo.drivers.ur_kinematics import UR_MODELS, beyond_limits, check_line, check_sequence, solve_tcp

log = logging.getLogger(__name__)


def pose_to_matrix(p) -> np.ndarray:
    """[x, y, z, rx, ry, rz] -> 4x4."""
    p = np.asarray(p, float).ravel()
    if p.shape != (6,):
        raise ValueError(f"a UR pose has 6 numbers, got {p.shape}")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(p[3:]).as_matrix()
    T[:3, 3] = p[:3]
    return T


def matrix_to_pose(T) -> list[float]:
    """4x4 -> [x, y, z, rx, ry, rz] (rotation vector of angle at most pi)."""
    T = np.asarray(T, float)
    return [*map(float, T[:3, 3]), *map(float, Rotation.from_matrix(T[:3, :3]).as_rotvec())]


def interfaces(host: str, frequency: float):
    """(RTDEControlInterface, RTDEReceiveInterface) connected to `host`."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError as e:
        raise DriverError(f"ur-rtde: the ur-rtde package is not installed (pip install 'targo[ur]'): {e}") from None
    try:
        return (rtde_control.RTDEControlInterface(host, frequency), rtde_receive.RTDEReceiveInterface(host, frequency))
    except RuntimeError as e:  # ur-rtde's own words: unreachable, "Please enable remote control on the robot!"
        raise DriverError(f"ur-rtde: cannot connect to {host}: {e}") from None


@dataclass(frozen=True, kw_only=True)
class UROptions:
    host: str = option(help="the controller's address", required=True)
    model: Literal["ur3e", "ur5e", "ur10e", "ur16e"] | None = option(
        None, "the arm: its reach, joint limits and singularities checked before each motion, as in a dry run"
    )
    wrist_margin_deg: float = option(5.0, "with model: refuse wrist 2 within this of 0 or 180 deg", min=0.0, max=30.0)
    home_joints: list[float] | None = option(None, "6 joint angles, rad (`home` needs them)")
    acceleration: float = option(1.2, "m/s^2 for moveL (capped by [safety] max_acceleration)", min=0.01, max=15.0)
    joint_acceleration: float = option(
        1.4, "rad/s^2 for moveJ (capped by [safety] max_joint_acceleration)", min=0.01, max=40.0
    )
    frequency: float = option(
        -1.0, "RTDE Hz; -1: the controller's default (500 on e-Series, 125 on CB3)", min=-1.0, max=500.0
    )

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host is empty")
        if self.home_joints is not None and (
            len(self.home_joints) != 6 or any(abs(q) > 2 * math.pi for q in self.home_joints)
        ):
            raise ValueError("home_joints must be 6 joint angles in radians, each within +-2 pi")
        if not (self.frequency == -1.0 or self.frequency >= 1.0):
            raise ValueError(f"frequency must be -1 (the default) or from 1 Hz, got {self.frequency}")


class URArm(Arm):
    """type = "ur-rtde". Options: host (the controller's address, required), home_joints (6 angles, rad),
    acceleration (m/s^2 for moveL, 1.2), joint_acceleration (rad/s^2, 1.4), frequency (RTDE Hz; -1 = the
    controller's default: 500 on e-Series, 125 on CB3)."""

    name = "ur-rtde"
    Options = UROptions

    def __init__(self, options: dict | UROptions, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.host = o.host
        self.home_joints = None if o.home_joints is None else np.asarray(o.home_joints, float)
        self.acceleration = o.acceleration
        self.joint_acceleration = o.joint_acceleration
        self.frequency = o.frequency
        self.model = None if o.model is None else UR_MODELS[o.model]
        self.wrist_margin = math.radians(o.wrist_margin_deg)
        self.T_flange_tcp = np.eye(4)
        self.control: Any = None  # ur_rtde.RTDEControlInterface once connected (the library has no stubs)
        self.receive: Any = None
        self.trace = []

    # --------------------------------------------------------------- connection and errors
    def connect(self) -> None:
        self.control, self.receive = interfaces(self.host, self.frequency)
        self._connected = True
        log.info(
            "%s: connected to %s (RTDE at %s Hz)",
            self.name,
            self.host,
            "the default" if self.frequency == -1 else self.frequency,
        )

    def disconnect(self) -> None:
        disconnect_all(i for i in (self.control, self.receive) if i is not None)
        self._connected = False

    def _call(self, what: str, fn, *args):
        self._require_connected()
        try:
            return fn(*args)
        except RuntimeError as e:  # ur-rtde raises RuntimeError when its socket is gone
            log.error("%s: lost the RTDE link to %s during %s: %s", self.name, self.host, what, e)
            raise ConnectionLost(f"{self.name}: lost the RTDE link to {self.host} during {what}: {e}") from None

    def _stopped(self) -> bool:
        r = self.receive
        return bool(
            self._call("a safety read", r.isProtectiveStopped) or self._call("a safety read", r.isEmergencyStopped)
        )

    def _moved(self, what: str, ok) -> None:
        if ok:
            return
        if self._stopped():
            raise ProtectiveStop(
                f"{self.name}: {what} stopped by a protective or emergency stop; clear it on the "
                "pendant, then run again"
            )
        if not self._call("a status read", self.control.isConnected):
            raise ConnectionLost(f"{self.name}: lost the RTDE link to {self.host} during {what}")
        raise DriverError(
            f"{self.name}: {what} failed (robot mode {self._call('a status read', self.receive.getRobotMode)}, "
            f"safety mode {self._call('a status read', self.receive.getSafetyMode)})"
        )

    def _ready(self, what: str) -> None:
        if self._stopped():
            raise ProtectiveStop(f"{self.name}: a protective or emergency stop is active; {what} refused")

    # --------------------------------------------------------------- the Arm interface
    def tcp_pose(self) -> np.ndarray:
        return pose_to_matrix(self._call("a pose read", self.receive.getActualTCPPose))

    def joint_positions(self) -> np.ndarray:
        return np.asarray(self._call("a joint read", self.receive.getActualQ), float)

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return pose_to_matrix(
            self._call("forward kinematics", self.control.getForwardKinematics, [float(x) for x in q], [0.0] * 6)
        )

    def home_pose(self) -> np.ndarray | None:
        return None if self.home_joints is None else self.forward_kinematics(self.home_joints)

    def set_tool(self, T_flange_tcp: np.ndarray) -> None:
        """The model's pre-checks put the TCP here; the controller's own TCP (set on the pendant) must match."""
        self.T_flange_tcp = np.asarray(T_flange_tcp, float).copy()

    def why_unreachable(self, T_base_tcp: np.ndarray) -> str:
        """The model's refusal (joint and limit named) when `model` is set, then the controller's IK and
        safety-limit checks."""
        T = np.asarray(T_base_tcp, float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            return "the pose is not a finite 4x4 matrix"
        if self.model is not None:
            sol = solve_tcp(self.model, self.T_flange_tcp, T, self.joint_positions(), self.wrist_margin)
            if sol.q is None:
                return f"{self.model.name}: {sol.why}"
        p = matrix_to_pose(T)
        if not self._call("an IK check", self.control.getInverseKinematicsHasSolution, p):
            return "the controller finds no IK solution"
        if not self._call("a safety-limit check", self.control.isPoseWithinSafetyLimits, p):
            return "outside the controller's safety limits"
        return ""

    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        return not self.why_unreachable(T_base_tcp)

    def check_motions(self, motions: list[Motion]) -> str:
        """Each target past the controller's checks, then (with `model`) the whole sequence on the model."""
        why = super().check_motions(motions)
        if why or self.model is None:
            return why
        why = check_sequence(
            self.model, self.T_flange_tcp, self.joint_positions(), motions, self.home_joints, self.wrist_margin
        )
        return f"{self.model.name}: {why}" if why else ""

    def _refuse(self, T: np.ndarray, why: str) -> UnreachableError:
        return UnreachableError(f"{self.name}: pose at {np.round(np.asarray(T)[:3, 3], 3).tolist()}: {why}")

    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        self._ready("moveL")
        why = self.why_unreachable(T_base_tcp)
        if why:
            raise self._refuse(T_base_tcp, why)
        if self.model is not None:  # the straight line itself, not only its end
            q, why, _ = check_line(self.model, self.T_flange_tcp, self.joint_positions(), T_base_tcp, self.wrist_margin)
            if q is None:
                raise self._refuse(T_base_tcp, f"{self.model.name}: {why}")
        self._moved(
            "moveL",
            self._call("moveL", self.control.moveL, matrix_to_pose(T_base_tcp), float(speed), self.acceleration),
        )

    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None:
        self._ready("moveJ")
        joints = [float(x) for x in q]
        if len(joints) != 6:
            raise ValueError("a UR joint target has 6 angles")
        if self.model is not None:
            why = beyond_limits(self.model, joints)
            if why:
                raise UnreachableError(f"{self.name} ({self.model.name}): {why}")
        if not self._call("a joint-limit check", self.control.isJointsWithinSafetyLimits, joints):
            raise UnreachableError("joint target outside the UR's safety limits")
        self._moved("moveJ", self._call("moveJ", self.control.moveJ, joints, float(speed), self.joint_acceleration))

    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        self._ready("moveJ_IK")
        why = self.why_unreachable(T_base_tcp)
        if why:
            raise self._refuse(T_base_tcp, why)
        self._moved(
            "moveJ_IK",
            self._call(
                "moveJ_IK", self.control.moveJ_IK, matrix_to_pose(T_base_tcp), float(speed), self.joint_acceleration
            ),
        )

    def home(self, speed: float = 0.5) -> None:
        if self.home_joints is None:
            raise ConfigError("[arm] ur-rtde: home_joints is not set (6 joint angles in radians)")
        self.move_joint(self.home_joints, speed)

    def stop(self) -> None:
        """Decelerate whatever runs (stopJ covers both; a blocking move is already stopped by the controller)."""
        if self.control is None:
            return
        best_effort(lambda: self.control.stopJ(2.0), f"{self.name}: stopJ")
