"""The three device interfaces every cell is made of: Camera, Arm, Gripper.

Small abstract bases in the LeRobot manner: connect/disconnect, context-manager use, typed errors.
Poses are 4x4 arrays in the arm's base frame; widths in metres; speeds in m/s (rad/s for joints).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from targo.core.errors import ConfigError, DriverError
from targo.core.gripper import GeometryOverrides, GripperGeometry, gripper_geometry
from targo.core.options import parse_options


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an undistorted (or rectified) image."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "K": self.K.ravel().tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        K = np.asarray(d["K"], float).reshape(3, 3)
        return cls(int(d["width"]), int(d["height"]), K[0, 0], K[1, 1], K[0, 2], K[1, 2])


@dataclass(frozen=True)
class FrameTruth:
    """What a simulated camera knows beside its image: the body shown at each pixel and the depth before noise.
    A real camera's frames carry none."""

    segmentation: np.ndarray  # (H, W) int32 body uid per pixel, -1 background
    depth: np.ndarray  # (H, W) float32 metres, noise-free

    def visible(self, uid: int) -> np.ndarray:
        """The pixels that show body `uid` (its true visible mask)."""
        return self.segmentation == uid


@dataclass
class RGBDFrame:
    """One capture: colour, depth in metres (0 = no reading), the intrinsics it was taken with, and when."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    intrinsics: Intrinsics
    timestamp: float  # seconds since the epoch
    truth: FrameTruth | None = None  # the simulator's ground truth; None on a real camera
    extra: dict = field(default_factory=dict)  # driver metadata (device timestamp, replay index)


@dataclass(frozen=True)
class GraspState:
    """What a gripper reports after closing: finger opening and whether it stopped on an object."""

    width: float
    object_detected: bool


def declared_geometry(model: str, overrides: GeometryOverrides | None, where: str = "[gripper]") -> GripperGeometry:
    """A gripper driver's geometry: its model's with the table's `geometry` overrides, or a ConfigError."""
    try:
        return gripper_geometry(model, overrides)
    except ValueError as e:
        raise ConfigError(f"{where} geometry: {e}") from None


GEOMETRY_HELP = "the hand's sizes where they differ from the model's (max_opening, finger_depth, tcp_offset, ...; m)"


@dataclass(frozen=True)
class NoOptions:
    """A driver that takes no options in its config table."""


class Device:
    """connect/disconnect with context-manager use; `name` is the config's type string.

    `Options` is the driver's typed config table (a dataclass of `targo.core.options.option` fields): the
    driver builds it with `self.parse(options)`, so a wrong key, type or range is one line naming the key, and
    `targo drivers list --json` prints it."""

    name: str = "device"
    kind: str = "device"  # the cell.toml section: camera, arm or gripper
    Options: type = NoOptions

    def __init__(self) -> None:
        self._connected = False

    def parse(self, options):
        """The driver's typed options from its config table (a dict) or as given (an Options instance)."""
        return parse_options(self.Options, options, f"[{self.kind}]")

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def _require_connected(self) -> None:
        if not self._connected:
            raise DriverError(f"{self.name}: not connected")

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()


class Camera(Device, abc.ABC):
    kind = "camera"
    mount: str = "fixed"  # or "wrist": moves with the arm (eye-in-hand)
    # colour rendered at N x and area-averaged down where the driver can (the sim, for the calibration's
    # board edges); a real camera ignores it
    rgb_supersample: int = 1
    # its frames carry `truth` (FrameTruth): the sim's cameras; the simulated operator clicks the target from it
    ground_truth: bool = False

    @property
    @abc.abstractmethod
    def intrinsics(self) -> Intrinsics: ...

    @abc.abstractmethod
    def capture(self) -> RGBDFrame:
        """One RGB-D frame, depth aligned to colour. Raises DriverError on a timeout or a dropped frame."""


@dataclass(frozen=True)
class Motion:
    """One motion of a planned sequence: `kind` "joint" (move_joint_to), "line" (move_linear),
    "line-or-joint" (a straight line, else a joint move) or "home" (`T` None); `stage` names it in a refusal."""

    stage: str
    kind: str
    T: np.ndarray | None = None


class Arm(Device, abc.ABC):
    """Capabilities a driver may have are declared here with their "not available" default: `trace` (TCP
    positions sampled while moving), `forward_kinematics` (None: cannot), `acceleration` and
    `joint_acceleration` (None: the driver takes none; else checked and capped by the motion limits)."""

    kind = "arm"
    acceleration: float | None = None  # m/s^2 for linear moves
    joint_acceleration: float | None = None  # rad/s^2 for joint moves

    def __init__(self) -> None:
        super().__init__()
        # Positions of the TCP the driver sampled while moving, for the recording; drivers that
        # cannot sample leave it empty and the trial runner records the start and end of each move.
        self.trace: list = []

    def set_tool(self, T_flange_tcp: np.ndarray) -> None:
        """The cell's hand puts the TCP here on the flange (its geometry's `tcp_offset`): an arm that models its
        own kinematics (the `kinematic` arm, the sim's UR) plans its TCP with it; one whose controller holds
        the TCP (a real UR: set the same offset on the pendant) ignores it."""

    def why_unreachable(self, T_base_tcp: np.ndarray) -> str:
        """Why the arm cannot reach the pose ("" when it can): a driver with a kinematic model names the joint
        and the limit; the default says only that there is no solution."""
        return "" if self.reachable(T_base_tcp) else "no IK solution within the joint limits"

    def home_pose(self) -> np.ndarray | None:
        """T_base_tcp where `home` goes, where the driver knows it before moving (None: it does not)."""
        return None

    def check_motions(self, motions: list[Motion]) -> str:
        """Why the sequence cannot be run from here ("stage: why"; "" when it can), before its first motion.
        The default checks each target from the current joints; an arm with a kinematic model follows the
        joints through the whole sequence, straight lines included, as the motions would."""
        for m in motions:
            if m.T is not None:
                why = self.why_unreachable(m.T)
                if why:
                    return f"{m.stage}: {why}"
        return ""

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray | None:
        """T_base_tcp at joint angles `q`; None where the driver cannot compute it (then joint targets
        cannot be checked against the limits and are refused)."""
        return None

    @abc.abstractmethod
    def tcp_pose(self) -> np.ndarray:
        """T_base_tcp now."""

    @abc.abstractmethod
    def joint_positions(self) -> np.ndarray: ...

    @abc.abstractmethod
    def reachable(self, T_base_tcp: np.ndarray) -> bool:
        """Whether an IK solution within the joint limits reaches the pose (checked before any motion)."""

    @abc.abstractmethod
    def move_linear(self, T_base_tcp: np.ndarray, speed: float = 0.1) -> None:
        """Straight-line TCP move. Raises UnreachableError before moving if any part of the line is out of reach."""

    @abc.abstractmethod
    def move_joint(self, q: np.ndarray, speed: float = 0.5) -> None: ...

    @abc.abstractmethod
    def move_joint_to(self, T_base_tcp: np.ndarray, speed: float = 0.5) -> None:
        """Joint-space move to a pose (IK, then interpolate the joints): for free-space moves high above the
        table, where a straight TCP line is not needed. Raises UnreachableError before moving."""

    @abc.abstractmethod
    def home(self, speed: float = 0.5) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop now (decelerate); safe to call from a signal handler's aftermath."""


class Gripper(Device, abc.ABC):
    """`geometry` is the hand the planners plan for, the labeller labels with and the recording draws: each
    driver sets its model's (targo.core.gripper.GRIPPER_MODELS), with the lab's `geometry` overrides, in its
    constructor; a gripper that sets none is refused when it is built (`make_driver`)."""

    kind = "gripper"
    geometry: GripperGeometry

    @property
    def max_width(self) -> float:
        """The opening the hand's geometry allows (the planners' width gate)."""
        return self.geometry.max_opening

    @abc.abstractmethod
    def activate(self) -> None: ...

    @abc.abstractmethod
    def open(self, width: float | None = None) -> None:
        """Open to `width` (default: fully)."""

    @abc.abstractmethod
    def grasp(self, force: float = 20.0, speed: float = 0.05) -> GraspState:
        """Close until stalled on an object or fully closed."""

    @abc.abstractmethod
    def width(self) -> float: ...
