"""An arm with no hardware behind it, for rehearsals: it holds the TCP pose it was last sent and reaches what
lies within a sphere about its shoulder. A cell whose arm is not connected yet (recorded frames, a gripper
emulator) plans, checks and records every motion of a trial with it, and nothing anywhere moves."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.errors import UnreachableError
from targo.core.geometry import pose
from targo.core.options import option
from targo.drivers.base import Arm
from targo.drivers.context import DriverContext

log = logging.getLogger(__name__)


def _vector(name: str, v: list[float], n: int) -> None:
    if len(v) != n:
        raise ValueError(f"{name} must be a list of {n} numbers, got {len(v)}")


@dataclass(frozen=True, kw_only=True)
class KinematicArmOptions:
    reach: float = option(0.85, "TCP poses within this distance of the shoulder are reachable, m", min=0.1, max=3.0)
    shoulder: list[float] = option([0.0, 0.0, 0.163], "the shoulder's position, base frame, m (a UR5e's)")
    home: list[float] = option([0.3, 0.0, 0.45], "the home TCP position, base frame, m (pointing down)")

    def __post_init__(self) -> None:
        _vector("shoulder", self.shoulder, 3)
        _vector("home", self.home, 3)
        if np.linalg.norm(np.subtract(self.home, self.shoulder)) > self.reach:
            raise ValueError(f"home {self.home} is beyond the reach ({self.reach} m) of the shoulder")


class KinematicArm(Arm):
    """type = "kinematic". Options: reach (m, 0.85), shoulder (base frame, m), home (TCP position, base
    frame, m; the hand points down there). Moves are instant and touch nothing; joint moves are refused."""

    name = "kinematic"
    Options = KinematicArmOptions

    def __init__(self, options: dict | KinematicArmOptions, context: DriverContext):
        super().__init__()
        o = self.parse(options)
        self.reach, self.shoulder = o.reach, np.asarray(o.shoulder, float)
        self.home_pose = pose(Rotation.from_euler("x", np.pi), o.home)
        self.T = self.home_pose.copy()

    def connect(self) -> None:
        self._connected = True
        log.info("%s: an arm without hardware (reach %.2f m): nothing moves", self.name, self.reach)

    def tcp_pose(self) -> np.ndarray:
        return self.T.copy()

    def joint_positions(self) -> np.ndarray:
        return np.zeros(6)

    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        T = np.asarray(T_base_tcp, float)
        return bool(np.isfinite(T).all() and np.linalg.norm(T[:3, 3] - self.shoulder) <= self.reach)

    def _go(self, T_base_tcp: np.ndarray) -> None:
        self._require_connected()
        if not self.reachable(T_base_tcp):
            raise UnreachableError(f"{self.name}: {np.round(T_base_tcp[:3, 3], 3).tolist()} is out of reach")
        self.T = np.asarray(T_base_tcp, float).copy()
        self.trace = [self.T[:3, 3].copy()]

    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        self._go(T_base_tcp)

    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        self._go(T_base_tcp)

    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None:
        raise UnreachableError(f"{self.name}: has no joints to move (it models the TCP only)")

    def home(self, speed: float = 0.5) -> None:
        self._go(self.home_pose)

    def stop(self) -> None:
        """Nothing is moving."""
