"""Camera, Arm and Gripper drivers for the simulated cell: thin views of one shared SimWorld."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from targo.core.errors import CameraTimeout, ConnectionLost, GripperFault, ProtectiveStop, UnreachableError
from targo.core.gripper import GeometryOverrides
from targo.core.options import option
from targo.drivers.base import (
    GEOMETRY_HELP,
    Arm,
    Camera,
    FrameTruth,
    GraspState,
    Gripper,
    Intrinsics,
    Motion,
    RGBDFrame,
)
from targo.drivers.context import DriverContext
from targo.drivers.sim.panda import T_TCP_WRIST_CAM

log = logging.getLogger(__name__)


_AT = "which call fails: 1 = the first capture, motion or gripper command"


@dataclass(frozen=True)
class SimCameraOptions:
    """A sim driver's table holds only its fault drill; simulation settings go in [sim]."""

    fault: Literal["timeout", "dropped-frame"] | None = option(None, "fault drill: the capture that fails")
    fault_at: int = option(1, _AT, min=1)


@dataclass(frozen=True)
class SimArmOptions:
    """`model`: the arm the world builds (read when the world is, by the cell's driver context)."""

    model: Literal["panda", "ur3e", "ur5e", "ur10e", "ur16e"] = option("panda", "the simulated arm")
    fault: Literal["protective-stop"] | None = option(None, "fault drill: the motion that stops")
    fault_at: int = option(1, _AT, min=1)


@dataclass(frozen=True)
class SimGripperOptions:
    """`model` and `geometry`: the hand the world builds on the arm (None: the arm's own, the Panda's hand, or
    a 2F-85 on a UR)."""

    model: Literal["panda", "robotiq-2f-85", "robotiq-2f-140", "onrobot-rg2", "onrobot-rg6"] | None = option(
        None, "the simulated hand (default: the arm's own; a UR carries a 2F-85)"
    )
    geometry: GeometryOverrides | None = option(None, GEOMETRY_HELP)
    fault: Literal["fault", "disconnect"] | None = option(None, "fault drill: the command that fails")
    fault_at: int = option(1, _AT, min=1)


class FaultDrill:
    """`fault = "..."` and `fault_at = N` in a sim driver's table: the N-th call that can fail (a capture, an
    arm motion, a gripper command; 1 = the first) fails as a real device would, to rehearse what a trial does
    with a fault."""

    def __init__(self, fault: str | None, at: int):
        self.fault, self.at, self.calls = fault, at, 0

    def tick(self) -> str | None:
        """Count one call; the fault's name when this call is the one that fails."""
        if self.fault is None:
            return None
        self.calls += 1
        if self.calls != self.at:
            return None
        log.warning("fault drill: %s at call %d", self.fault, self.calls)
        return self.fault


class SimCamera(Camera):
    """The TARGO side-view camera: 640x480, f = 540, depth with Gaussian noise."""

    name = "sim camera"
    Options = SimCameraOptions
    ground_truth = True

    def __init__(self, options: dict, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.drill = FaultDrill(o.fault, o.fault_at)
        self.world = context.sim_world()
        # colour rendered at N x and area-averaged down, as a sensor integrates light over a pixel; the
        # calibration uses 2 (the tiny renderer's one sample per pixel staircases a board's edges)
        self.rgb_supersample = 1

    @property
    def intrinsics(self) -> Intrinsics:
        return self.world.intrinsics

    def pose(self) -> np.ndarray:
        """T_base_cam now (the true pose: the simulator's ground truth)."""
        return self.world.T_base_cam

    def capture(self) -> RGBDFrame:
        self._require_connected()
        fault = self.drill.tick()
        if fault == "timeout":
            raise CameraTimeout(f"{self.name}: no frame within the timeout (fault drill)")
        if fault == "dropped-frame":
            raise CameraTimeout(f"{self.name}: frame dropped (fault drill)")
        T = self.pose()
        rgb, depth, seg = self.world.render(T)
        if self.rgb_supersample > 1:
            rgb = self.world.render_rgb(T, supersample=self.rgb_supersample)
        return RGBDFrame(rgb, self.world.noisy_depth(depth), self.intrinsics, time.time(), truth=FrameTruth(seg, depth))


class SimWristCamera(SimCamera):
    """The same sensor mounted on the wrist (eye-in-hand): beside the hand, looking along the approach axis."""

    name = "sim wrist camera"
    mount = "wrist"

    def pose(self) -> np.ndarray:
        return self.world.tcp_pose() @ T_TCP_WRIST_CAM


class SimArm(Arm):
    """The world's arm (the Panda, or a UR e-Series), moved by IK within its joint limits through the physics
    engine."""

    name = "sim arm"
    Options = SimArmOptions

    def __init__(self, options: dict, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.drill = FaultDrill(o.fault, o.fault_at)
        self.world = context.sim_world()
        self.trace = []
        self.protective_stopped = False

    def _motion(self) -> None:
        self._require_connected()
        if self.protective_stopped:
            raise ProtectiveStop(f"{self.name}: protective stop is active; clear it on the controller")
        if self.drill.tick() == "protective-stop":
            self.protective_stopped = True
            self.stop()
            raise ProtectiveStop(f"{self.name}: protective stop (fault drill)")

    def tcp_pose(self) -> np.ndarray:
        return self.world.tcp_pose()

    def joint_positions(self) -> np.ndarray:
        return self.world.joints()

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return self.world.kin.fk(np.asarray(q, float))

    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        return not self.why_unreachable(T_base_tcp)

    def why_unreachable(self, T_base_tcp: np.ndarray) -> str:
        T = np.asarray(T_base_tcp, float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            return "the pose is not a finite 4x4 matrix"
        return self.world.kin.why_unreachable(T, self.world.joints())

    def check_motions(self, motions: list[Motion]) -> str:
        return self.world.kin.check_motions(self.world.joints(), motions, self.world.home_joints)

    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        self._motion()
        path, step = self.world.linear_joint_path(T_base_tcp)
        self.world.track(path, max(step / max(speed, 1e-3), 1.0 / 240.0), self.trace)

    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None:
        self._motion()
        q = np.asarray(q, float)
        kin = self.world.kin
        if np.any(q < kin.lower) or np.any(q > kin.upper):
            raise UnreachableError("joint target outside the joint limits")
        q0 = self.world.joints()
        n = max(1, int(math.ceil(np.max(np.abs(q - q0)) / 0.02)))
        path = [q0 + (q - q0) * s for s in np.linspace(0, 1, n + 1)[1:]]
        self.world.track(path, max(0.02 / max(speed, 1e-3), 1.0 / 240.0), self.trace)

    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        q = self.world.kin.ik(T_base_tcp, self.world.joints())
        if q is None:
            why = self.world.kin.why_unreachable(T_base_tcp, self.world.joints())
            raise UnreachableError(f"pose at {np.round(T_base_tcp[:3, 3], 3).tolist()}: {why}")
        self.move_joint(q, speed)

    def home_pose(self) -> np.ndarray | None:
        return None if self.world.home_joints is None else self.forward_kinematics(self.world.home_joints)

    def home(self, speed: float = 0.5) -> None:
        if self.world.home_joints is None:  # set by the world's first reset
            raise UnreachableError("the simulated arm has no home yet: the world was never reset")
        self.move_joint(self.world.home_joints, speed)

    def stop(self) -> None:
        self.world._command_joints(self.world.joints())


class SimGripper(Gripper):
    """The world's hand (the Panda's, 0.08 m, or the cell's model on a UR): two fingers under force-limited
    position control. Its geometry is the world's, built from this table by the driver context."""

    name = "sim gripper"
    Options = SimGripperOptions

    def __init__(self, options: dict, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.drill = FaultDrill(o.fault, o.fault_at)
        self.world = context.sim_world()
        self.geometry = self.world.hand
        self.lost = False

    def _command(self) -> None:
        self._require_connected()
        if self.lost:
            raise ConnectionLost(f"{self.name}: the link is down (fault drill)")
        fault = self.drill.tick()
        if fault == "fault":
            raise GripperFault(f"{self.name}: fault: overcurrent (fault drill)")
        if fault == "disconnect":
            self.lost = True
            raise ConnectionLost(f"{self.name}: lost the link (fault drill)")

    def activate(self) -> None:
        self._require_connected()

    def open(self, width: float | None = None) -> None:
        self._command()
        target = self.max_width if width is None else float(np.clip(width, 0.0, self.max_width))
        self.world.hold_fingers(target, force=20.0)
        for _ in range(60):
            self.world.step(4)
            if abs(self.world.finger_width() - target) < 1e-3:
                break

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        self._command()
        self.world.hold_fingers(0.0, force=force)
        last = self.world.finger_width()
        for _ in range(60):  # until the fingers stall (at most 1 s)
            self.world.step(4)
            w = self.world.finger_width()
            if abs(w - last) < 5e-5:
                break
            last = w
        w = self.world.finger_width()
        return GraspState(w, bool(w > 0.004 and self.world.finger_contacts()))

    def width(self) -> float:
        return self.world.finger_width()


class MirroredGripper(Gripper):
    """A real gripper driver in a simulated cell (bring-up against an emulator): every command goes to the
    driver first, so its faults and timing are the real ones, then the same command moves the sim's
    fingers, so the trial is physically real and the judge reads the sim's grasp, not the emulator's
    "object detected" (which knows nothing of the simulated object)."""

    def __init__(self, real: Gripper, context: DriverContext):
        super().__init__()
        self.real = real
        self.sim = SimGripper({}, context)
        self.name = f"{real.name} (mirrored on the sim's fingers)"
        # the lab's hand, as far as the sim's fingers open
        self.geometry = real.geometry.replaced(max_opening=min(real.geometry.max_opening, self.sim.max_width))

    @property
    def is_connected(self) -> bool:
        return self.real.is_connected and self.sim.is_connected

    def connect(self) -> None:
        self.real.connect()
        self.sim.connect()

    def disconnect(self) -> None:
        try:
            self.real.disconnect()
        finally:
            self.sim.disconnect()

    def activate(self) -> None:
        self.real.activate()
        self.sim.activate()

    def open(self, width: float | None = None) -> None:
        self.real.open(width)
        self.sim.open(width)

    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        self.real.grasp(force, speed)
        return self.sim.grasp(force, speed)

    def width(self) -> float:
        return self.sim.width()
