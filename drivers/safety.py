"""Motion safety around every arm: no command outside the limits reaches a driver.

`SafeArm` wraps any Arm. Before a motion it checks the target TCP pose against the tool box (base frame),
the minimum height above the table and the tool's tilt from straight down; a straight-line move must also
be no longer than `max_step` (box and height are convex, so a line between two allowed poses stays allowed);
the arm must report the pose reachable. Speeds are capped, never raised. Every number that reaches the
driver is finite and within its limit: a speed that is not a positive finite number, a pose that is not a
rigid transform (orthonormal rotation, bottom row 0 0 0 1), a joint vector of the wrong length or with a
NaN, and a driver acceleration that is not positive and finite are refused. A refused command raises
SafetyLimitError before anything is sent. With `dry_run` nothing is sent at all: the commands are checked and
recorded, and the wrapper tracks where the arm would be. `stop()` always goes through.

Joint-space moves (`move_joint_to`) are checked at their target; their path between is the driver's, high
above the table in the trial. `home()` goes to the driver's configured home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from targo.core.errors import ConfigError, SafetyLimitError, UnreachableError
from targo.core.geometry import rigid_violation, rounded, transform_points
from targo.core.options import option
from targo.core.workspace import Container, Workspace
from targo.drivers.base import Arm, GraspState, Gripper, Motion


def _positive(name: str, v: float) -> None:
    if v <= 0:
        raise ValueError(f"{name} must be a positive finite number, not {v!r}")


@dataclass(frozen=True, kw_only=True)
class SafetySection:
    """[safety]: the cell's motion limits, the one place they are read and checked (a key that is unknown,
    mistyped, not finite or not positive is one line naming it). Unset boxes span the cell (`limits_for`)."""

    box_min: list[float] | None = option(None, "the TCP box's low corner, base frame, m (default: around the cell)")
    box_max: list[float] | None = option(None, "its high corner, base frame, m")
    min_height: float = option(0.005, "the TCP's lowest height above the table, m", max=1.0)
    max_speed: float = option(0.25, "straight-line moves, m/s", max=3.0)
    max_joint_speed: float = option(1.0, "joint-space moves, rad/s", max=6.3)
    max_acceleration: float = option(1.2, "for drivers that take one, m/s^2", max=20.0)
    max_step: float = option(0.8, "the longest straight-line move, m", max=3.0)
    max_tilt_deg: float = option(90.0, "the tool's z axis from straight down, deg", max=180.0)
    max_joint_acceleration: float = option(1.4, "for drivers that take one, rad/s^2", max=40.0)

    def __post_init__(self) -> None:
        for name in ("box_min", "box_max"):
            v = getattr(self, name)
            if v is not None and len(v) != 3:
                raise ValueError(f"{name} must be three finite numbers [x, y, z] (m, base frame)")
        for name in RATE_KEYS:
            _positive(name, getattr(self, name))
        lo, hi = self.box_min, self.box_max
        if lo is not None and hi is not None and any(a >= b for a, b in zip(lo, hi)):
            raise ValueError("box_min must be below box_max on every axis")


RATE_KEYS = (
    "min_height",
    "max_speed",
    "max_joint_speed",
    "max_acceleration",
    "max_step",
    "max_tilt_deg",
    "max_joint_acceleration",
)
_DEFAULT = SafetySection()


@dataclass(frozen=True)
class MotionLimits:
    """The limits in force: the TCP box (base frame), the table's height and [safety]'s rates (its defaults
    are SafetySection's)."""

    box_min: tuple[float, float, float]  # TCP position bounds, base frame (m)
    box_max: tuple[float, float, float]
    table_z: float
    min_height: float = _DEFAULT.min_height
    max_speed: float = _DEFAULT.max_speed
    max_joint_speed: float = _DEFAULT.max_joint_speed
    max_acceleration: float = _DEFAULT.max_acceleration
    max_step: float = _DEFAULT.max_step
    max_tilt_deg: float = _DEFAULT.max_tilt_deg
    max_joint_acceleration: float = _DEFAULT.max_joint_acceleration

    def __post_init__(self):
        """Limits that cannot switch a check off, however they were built: finite, positive, the box ordered,
        the tilt at most 180 deg."""
        for k in ("box_min", "box_max"):
            v = getattr(self, k)
            if len(v) != 3 or not all(_finite(x) for x in v):
                raise ConfigError(f"[safety] {k} must be three finite numbers [x, y, z] (m, base frame)")
        if any(a >= b for a, b in zip(self.box_min, self.box_max)):
            raise ConfigError("[safety] box_min must be below box_max on every axis")
        if not _finite(self.table_z):
            raise ConfigError(f"the table height {self.table_z!r} is not a finite number")
        for k in RATE_KEYS:
            v = getattr(self, k)
            if not _finite(v) or v <= 0:
                raise ConfigError(f"[safety] {k} must be a positive finite number, not {v!r}")
        if self.max_tilt_deg > 180:
            raise ConfigError(f"[safety] max_tilt_deg must be at most 180, not {self.max_tilt_deg:g}")

    def violations(self, T_base_tcp: np.ndarray) -> list[str]:
        """Why the pose is not allowed (empty when it is)."""
        try:
            T = np.asarray(T_base_tcp, float)
        except (TypeError, ValueError):
            return ["not a finite 4x4 pose"]
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return ["not a finite 4x4 pose"]
        broken = rigid_violation(T)
        if broken:
            return [broken]
        p, why = T[:3, 3], []
        lo, hi = np.asarray(self.box_min), np.asarray(self.box_max)
        if np.any(p < lo) or np.any(p > hi):
            why.append(f"TCP {rounded(p, 3)} outside the [safety] tool box {rounded(lo, 3)}..{rounded(hi, 3)}")
        if p[2] < self.table_z + self.min_height:
            why.append(f"TCP {p[2]:.3f} m is below the minimum height {self.table_z + self.min_height:.3f} m")
        down = -T[:3, 2] / max(np.linalg.norm(T[:3, 2]), 1e-12)
        tilt = float(np.degrees(np.arccos(np.clip(down[2], -1.0, 1.0))))
        if tilt > self.max_tilt_deg + 1e-9:
            why.append(f"tool tilted {tilt:.0f} deg from straight down (limit {self.max_tilt_deg:g})")
        return why

    def describe(self) -> str:
        lo, hi = np.round(self.box_min, 3).tolist(), np.round(self.box_max, 3).tolist()
        return (
            f"tool box {lo}..{hi} m, at least {self.min_height:g} m above the "
            f"table, at most {self.max_speed:g} m/s, {self.max_joint_speed:g} rad/s, steps of {self.max_step:g} m"
        )


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def checked_speed(speed, cap: float, unit: str = "m/s") -> float:
    """`speed` capped at `cap`; SafetyLimitError unless it is a positive finite number (min(nan, cap) would be
    nan, and a negative speed is no speed)."""
    try:
        v = float(speed)
    except (TypeError, ValueError):
        raise SafetyLimitError(f"motion refused: speed {speed!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise SafetyLimitError(f"motion refused: speed {v!r} {unit} is not a positive finite number")
    return min(v, cap)


def limits_for(
    workspace: Workspace, container: Container | None, home_tcp: np.ndarray, safety: SafetySection = _DEFAULT
) -> MotionLimits:
    """The cell's limits: [safety]'s where given; the default box spans the workspace, the container and the
    home pose with 0.15 m around them, from the table up to 0.35 m over the highest of them."""
    table_z = float(transform_points(workspace.T_base_task, np.array([[0.0, 0.0, workspace.table_z]]))[0, 2])
    parts = [workspace.corners_base(), np.asarray(home_tcp, float)[None, :3, 3]]
    if container is not None:  # its floor and the top of its walls
        c, h = np.asarray(container.center, float), np.asarray(container.half_extents, float)
        parts.append(c + np.array([[-1, -1, 0], [1, 1, 2]]) * h)
    pts = np.concatenate(parts)
    box_min = (pts.min(axis=0) - 0.15).tolist()
    box_max = (pts.max(axis=0) + np.array([0.15, 0.15, 0.35])).tolist()
    box_min[2] = table_z
    lo = tuple(float(x) for x in (safety.box_min or box_min))
    hi = tuple(float(x) for x in (safety.box_max or box_max))
    rates = {k: getattr(safety, k) for k in RATE_KEYS}
    return MotionLimits(lo, hi, table_z, **rates)  # type: ignore[arg-type]


@dataclass
class Command:
    kind: str  # "linear", "joint_to", "joint", "home"
    pose: np.ndarray | None
    speed: float
    dry_run: bool


@dataclass
class SafeArm(Arm):
    arm: Arm
    limits: MotionLimits
    dry_run: bool = False
    commands: list = field(default_factory=list)  # every command let through (sent, or recorded in a dry run)

    def __post_init__(self):
        super().__init__()
        self.name = self.arm.name
        self._virtual: np.ndarray | None = None
        self._check_accelerations()

    def _check_accelerations(self) -> None:
        """Drivers that take an acceleration (a UR's moveL and moveJ): positive, finite and capped."""
        for key, cap in (
            ("acceleration", self.limits.max_acceleration),
            ("joint_acceleration", self.limits.max_joint_acceleration),
        ):
            v = getattr(self.arm, key)  # declared on Arm (None: the driver takes none)
            if v is None:
                continue
            if not _finite(v) or v <= 0:
                raise SafetyLimitError(f"[arm] {key} must be a positive finite number, not {v!r}")
            setattr(self.arm, key, min(float(v), cap))

    # --------------------------------------------------------------- pass-through
    @property
    def trace(self):
        return [] if self.dry_run else self.arm.trace

    @trace.setter
    def trace(self, value):
        if not self.dry_run:
            self.arm.trace = value

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected

    def connect(self) -> None:
        self.arm.connect()

    def disconnect(self) -> None:
        self.arm.disconnect()

    def tcp_pose(self) -> np.ndarray:
        if self.dry_run and self._virtual is not None:
            return self._virtual.copy()
        return self.arm.tcp_pose()

    def joint_positions(self) -> np.ndarray:
        return self.arm.joint_positions()

    def stop(self) -> None:
        self.arm.stop()

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray | None:
        return self.arm.forward_kinematics(q)

    def set_tool(self, T_flange_tcp: np.ndarray) -> None:
        self.arm.set_tool(T_flange_tcp)

    def home_pose(self) -> np.ndarray | None:
        return self.arm.home_pose()

    def why_unreachable(self, T_base_tcp: np.ndarray) -> str:
        """The motion limits' refusals first, then the arm's."""
        return "; ".join(self.limits.violations(T_base_tcp)) or self.arm.why_unreachable(T_base_tcp)

    def check_motions(self, motions: list[Motion]) -> str:
        """Every target against the motion limits first, then the arm's check of the whole sequence."""
        for m in motions:
            if m.T is not None:
                why = self.limits.violations(m.T)
                if why:
                    return f"{m.stage}: " + "; ".join(why)
        return self.arm.check_motions(motions)

    # --------------------------------------------------------------- checked motion
    def _check_pose(self, T: np.ndarray) -> None:
        why = self.limits.violations(T)
        if why:
            raise SafetyLimitError("motion refused: " + "; ".join(why))

    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        return not self.limits.violations(T_base_tcp) and self.arm.reachable(T_base_tcp)

    def _reach(self, T: np.ndarray) -> None:
        why = self.arm.why_unreachable(T)
        if why:
            raise UnreachableError(f"pose at {rounded(T[:3, 3], 3)} is out of the arm's reach: {why}")

    def _send(self, kind: str, T: np.ndarray | None, speed: float, call) -> None:
        self._check_accelerations()  # a driver's value changed since: checked again before anything is sent
        self.commands.append(Command(kind, None if T is None else np.array(T, float), speed, self.dry_run))
        if self.dry_run:
            if T is not None:
                self._virtual = np.array(T, float)
            return
        call()

    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        self._check_pose(T_base_tcp)
        T = np.asarray(T_base_tcp, float)
        step = float(np.linalg.norm(T[:3, 3] - self.tcp_pose()[:3, 3]))
        if step > self.limits.max_step:
            raise SafetyLimitError(
                f"motion refused: a straight move of {step:.3f} m is longer than the limit {self.limits.max_step:g} m"
            )
        self._reach(T)
        v = checked_speed(speed, self.limits.max_speed)
        self._send("linear", T, v, lambda: self.arm.move_linear(T, v))

    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        self._check_pose(T_base_tcp)
        T = np.asarray(T_base_tcp, float)
        self._reach(T)
        v = checked_speed(speed, self.limits.max_joint_speed, "rad/s")
        self._send("joint_to", T, v, lambda: self.arm.move_joint_to(T, v))

    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None:
        q = self._check_joints(q)
        T = self.arm.forward_kinematics(q)
        if T is None:
            raise SafetyLimitError(
                "motion refused: a joint target cannot be checked without the driver's forward kinematics; use a pose"
            )
        T = np.asarray(T, float)
        self._check_pose(T)
        v = checked_speed(speed, self.limits.max_joint_speed, "rad/s")
        self._send("joint", T, v, lambda: self.arm.move_joint(q, v))

    def _check_joints(self, q) -> np.ndarray:
        """A finite joint vector of the arm's own length (what it reports now)."""
        try:
            q = np.asarray(q, float)
        except (TypeError, ValueError):
            raise SafetyLimitError("motion refused: the joint target is not a vector of numbers") from None
        n = len(np.atleast_1d(self.arm.joint_positions()))
        if q.shape != (n,):
            raise SafetyLimitError(f"motion refused: a joint target of shape {list(q.shape)} for an arm of {n} joints")
        if not np.all(np.isfinite(q)):
            raise SafetyLimitError("motion refused: the joint target is not finite")
        return q

    def home(self, speed: float = 0.5) -> None:
        v = checked_speed(speed, self.limits.max_joint_speed, "rad/s")
        self._send("home", None, v, lambda: self.arm.home(v))
        if self.dry_run:
            self._virtual = None  # back where it started


class DryRunGripper(Gripper):
    """A dry run's gripper: connected and read (its width), never commanded; closing reports nothing held."""

    def __init__(self, gripper: Gripper):
        super().__init__()
        self.gripper = gripper
        self.name = gripper.name
        self.geometry = gripper.geometry
        self.commands: list[str] = []

    @property
    def is_connected(self) -> bool:
        return self.gripper.is_connected

    def connect(self) -> None:
        self.gripper.connect()

    def disconnect(self) -> None:
        self.gripper.disconnect()

    def activate(self) -> None:
        self.commands.append("activate")

    def open(self, width: float | None = None) -> None:
        self.commands.append("open")

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        self.commands.append("grasp")
        return GraspState(0.0, False)

    def width(self) -> float:
        return self.max_width
