"""The Cell: a trial's connected drivers, the camera pose in use, and the cell's geometry, typed by the
drivers' interfaces. Its constructor puts the arm behind the motion limits (and, for a dry run, the gripper
behind a recorder), so no Cell, however it was built, has an arm without limits."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from targo.core.geometry import invert
from targo.core.teardown import disconnect_all
from targo.core.workspace import Container, Workspace
from targo.drivers.base import Arm, Camera, Gripper
from targo.drivers.safety import DryRunGripper, MotionLimits, SafeArm

if TYPE_CHECKING:  # the simulator loads PyBullet: only a simulated cell imports it
    from targo.drivers.sim.world import SimWorld


@dataclass(frozen=True)
class CellCalibration:
    """A hand-eye calibration file as a cell uses it (`targo.calibration.files.load_cell_calibration`)."""

    path: str
    mode: str  # "eye-to-hand" (T_base_cam) or "eye-in-hand" (T_gripper_cam)
    transform: np.ndarray
    created_at: str | None = None
    cell: str | None = None  # the cell it was made on
    intrinsics: dict | None = None  # {"width", "height", "K"} it was solved with
    document: dict = field(default_factory=dict)  # the whole file


@dataclass
class Cell:
    """Everything a trial needs. `sim` is the PyBullet world when the cell is simulated (ground truth for
    set-up, occlusion and judging) and None on a real cell; a real cell's `T_base_cam` comes from its
    calibration and is None without one (such a cell may only calibrate)."""

    name: str
    camera: Camera
    arm: Arm
    gripper: Gripper
    T_base_cam: np.ndarray | None
    workspace: Workspace
    container: Container
    limits: MotionLimits
    dry_run: bool = False
    sim: SimWorld | None = None
    calibration_source: str = "sim ground truth"
    calibration: CellCalibration | None = None
    calibration_path: str | None = None  # set, or configured but not yet made

    def __post_init__(self) -> None:
        if not isinstance(self.arm, SafeArm):
            self.arm = SafeArm(self.arm, self.limits, dry_run=self.dry_run)
        if self.dry_run and not isinstance(self.gripper, DryRunGripper):
            self.gripper = DryRunGripper(self.gripper)

    @property
    def T_task_cam(self) -> np.ndarray:
        if self.T_base_cam is None:
            raise ValueError(f"cell {self.name!r} has no camera pose (no eye-to-hand calibration)")
        return invert(self.workspace.T_base_task) @ self.T_base_cam

    @property
    def commands(self) -> list:
        """Every arm command the limits let through: sent, or in a dry run recorded instead."""
        assert isinstance(self.arm, SafeArm)  # __post_init__ made it one
        return self.arm.commands

    def connect(self) -> None:
        for d in (self.camera, self.arm, self.gripper):
            d.connect()

    def disconnect(self) -> None:
        disconnect_all((self.camera, self.arm, self.gripper))

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()


@dataclass
class CameraView:
    """What checking a prompt on a real cell needs, and no more: the camera (connected), where it looks from
    (T_base_cam, None without a calibration) and the workspace. `targo select` opens only this, so it works
    with the arm and the gripper off."""

    name: str
    camera: Camera
    T_base_cam: np.ndarray | None
    workspace: Workspace
    sim: SimWorld | None = None

    @property
    def T_task_cam(self) -> np.ndarray:
        if self.T_base_cam is None:
            raise ValueError(f"cell {self.name!r} has no camera pose (no eye-to-hand calibration)")
        return invert(self.workspace.T_base_task) @ self.T_base_cam

    def disconnect(self) -> None:
        disconnect_all((self.camera,))

    def __enter__(self) -> CameraView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()
