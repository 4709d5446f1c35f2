"""The parallel-jaw gripper's geometry, written down once per model: the planners' collision check and width
gate, the antipodal planner's finger band, the labeller's pre-rejection, the free-floating hand that datagen
and the benchmark execute grasps with, and the recording's hand outline all read the cell's one
`GripperGeometry` (its gripper driver declares it), so the planner's and the labeller's hand cannot drift
apart, and a cell with a 2F-140 plans for a 2F-140.

Grasp frame (VGN/GIGA/TARGO): origin at the TCP between the finger bases, +z the approach, the fingers close
along +-y and reach `finger_depth` along +z. Boxes are (min xyz, max xyz) in that frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

Box = tuple[tuple[float, float, float], tuple[float, float, float]]

# The Panda hand's collision mesh as two boxes: 0.2 m along the closing axis, narrower near the fingers.
PANDA_PALM: tuple[Box, ...] = (
    ((-0.023, -0.104, -0.045), (0.023, 0.104, -0.003)),
    ((-0.033, -0.106, -0.096), (0.033, 0.106, -0.045)),
)


@dataclass(frozen=True)
class GripperGeometry:
    """A parallel-jaw gripper: its stroke, its fingers' size and its palm, in metres."""

    max_opening: float = 0.08  # between the fingers' inner faces, fully open
    finger_depth: float = 0.05  # how far the fingers reach beyond the TCP along the approach
    finger_half_width: float = 0.011  # the fingers' half extent along x
    finger_thickness: float = 0.018  # along y, outwards from the inner face
    finger_back: float = 0.01  # the fingers start this far behind the TCP (along -z)
    palm_boxes: tuple[Box, ...] = PANDA_PALM
    # from the tool flange to the grasp frame's origin along the flange's z: the TCP to set on the controller
    tcp_offset: float = 0.0656
    name: str = "panda"

    def finger_box(self, side: int) -> tuple[np.ndarray, np.ndarray]:
        """One finger's box in its own frame, whose origin is the finger's inner face on the closing axis
        (`side` +1: the finger at +y, -1: at -y)."""
        y0, y1 = (0.0, self.finger_thickness) if side > 0 else (-self.finger_thickness, 0.0)
        lo = np.array([-self.finger_half_width, y0, -self.finger_back])
        hi = np.array([self.finger_half_width, y1, self.finger_depth])
        return lo, hi

    def finger_boxes(self, opening: float | None = None) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Both fingers' boxes in the grasp frame at `opening` (default: fully open)."""
        o = (self.max_opening if opening is None else opening) / 2
        boxes = []
        for side in (1, -1):
            lo, hi = self.finger_box(side)
            shift = np.array([0.0, side * o, 0.0])
            boxes.append((lo + shift, hi + shift))
        return tuple(boxes)

    def palm(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """The palm's boxes as arrays."""
        return tuple((np.array(lo, float), np.array(hi, float)) for lo, hi in self.palm_boxes)

    def closing_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box the fingers sweep while closing from fully open."""
        (lo_pos, hi_pos), (lo_neg, _) = self.finger_boxes()
        return np.minimum(lo_pos, lo_neg), hi_pos.copy()

    def key(self) -> tuple:
        """A hashable identity (the sim caches one hand model per geometry)."""
        return (
            self.max_opening,
            self.finger_depth,
            self.finger_half_width,
            self.finger_thickness,
            self.finger_back,
            self.palm_boxes,
        )

    def replaced(self, **changes) -> GripperGeometry:
        """This geometry with some fields changed (a lab's own fingers), checked."""
        out = replace(self, **changes)
        out.check()
        return out

    def check(self) -> None:
        """ValueError unless every size is finite and positive and every palm box is ordered."""
        sizes = {
            "max_opening": self.max_opening,
            "finger_depth": self.finger_depth,
            "finger_half_width": self.finger_half_width,
            "finger_thickness": self.finger_thickness,
        }
        for k, v in sizes.items():
            if not (math.isfinite(v) and 0.0 < v <= 0.5):
                raise ValueError(f"{k} must be in (0, 0.5] m, got {v!r}")
        if not (math.isfinite(self.finger_back) and 0.0 <= self.finger_back <= 0.2):
            raise ValueError(f"finger_back must be in [0, 0.2] m, got {self.finger_back!r}")
        if not (math.isfinite(self.tcp_offset) and 0.0 <= self.tcp_offset <= 0.6):
            raise ValueError(f"tcp_offset must be in [0, 0.6] m, got {self.tcp_offset!r}")
        for i, (lo, hi) in enumerate(self.palm_boxes):
            if not all(math.isfinite(v) and abs(v) <= 0.6 for v in (*lo, *hi)) or any(a >= b for a, b in zip(lo, hi)):
                raise ValueError(f"palm box {i}: needs finite min < max in x, y and z (within 0.6 m), got {lo}, {hi}")


PANDA_HAND = GripperGeometry()


def _palm(knuckle: tuple[float, float, float], body: tuple[float, float, float]) -> tuple[Box, Box]:
    """Two palm boxes from their half extents (x, y) and the z where each ends: the finger linkage between
    the finger bases and the knuckle depth, then the body back to `body`'s z."""
    kx, ky, kz = knuckle
    bx, by, bz = body
    return ((-kx, -ky, kz), (kx, ky, -0.003)), ((-bx, -by, bz), (bx, by, kz))


# Nominal outlines from the makers' published drawings (stroke, finger pads, the height of the flange to the
# fingertips with the standard coupling), rounded to the millimetre; a lab measures its own hand and sets
# `[gripper] geometry` where its fingers differ (docs/real-cell.md).
GRIPPER_MODELS: dict[str, GripperGeometry] = {
    "panda": PANDA_HAND,
    "robotiq-2f-85": GripperGeometry(
        max_opening=0.085,
        finger_depth=0.040,
        finger_half_width=0.011,  # 22 mm pads
        finger_thickness=0.022,
        finger_back=0.010,
        palm_boxes=_palm((0.017, 0.071, -0.050), (0.0375, 0.0485, -0.100)),
        tcp_offset=0.132,  # fingertips 0.172 m from the flange with the coupling
        name="robotiq-2f-85",
    ),
    "robotiq-2f-140": GripperGeometry(
        max_opening=0.140,
        finger_depth=0.050,
        finger_half_width=0.0135,  # 27 mm pads
        finger_thickness=0.025,
        finger_back=0.010,
        palm_boxes=_palm((0.019, 0.100, -0.060), (0.0375, 0.0485, -0.110)),
        tcp_offset=0.182,  # fingertips 0.232 m from the flange
        name="robotiq-2f-140",
    ),
    "onrobot-rg2": GripperGeometry(
        max_opening=0.110,
        finger_depth=0.040,
        finger_half_width=0.010,
        finger_thickness=0.020,
        finger_back=0.010,
        palm_boxes=_palm((0.015, 0.078, -0.050), (0.028, 0.045, -0.110)),
        tcp_offset=0.155,  # fingertips 0.195 m from the flange with the Quick Changer
        name="onrobot-rg2",
    ),
    "onrobot-rg6": GripperGeometry(
        max_opening=0.160,
        finger_depth=0.050,
        finger_half_width=0.012,
        finger_thickness=0.024,
        finger_back=0.010,
        palm_boxes=_palm((0.018, 0.106, -0.060), (0.033, 0.050, -0.120)),
        tcp_offset=0.212,  # fingertips 0.262 m from the flange with the Quick Changer
        name="onrobot-rg6",
    ),
}


@dataclass(frozen=True, kw_only=True)
class GeometryOverrides:
    """`[gripper] geometry = { ... }`: the fields of a lab's hand that differ from its model's (metres)."""

    max_opening: float | None = None
    finger_depth: float | None = None
    finger_half_width: float | None = None
    finger_thickness: float | None = None
    finger_back: float | None = None
    tcp_offset: float | None = None
    palm_boxes: list[list[float]] | None = None  # each [x0, y0, z0, x1, y1, z1] in the grasp frame

    def __post_init__(self) -> None:
        if self.palm_boxes is not None and any(len(b) != 6 for b in self.palm_boxes):
            raise ValueError("geometry palm_boxes: each box is [x0, y0, z0, x1, y1, z1]")


def gripper_geometry(model: str, overrides: GeometryOverrides | None = None) -> GripperGeometry:
    """A model's geometry with a lab's overrides applied (ValueError naming what is wrong)."""
    if model not in GRIPPER_MODELS:
        raise ValueError(f"no gripper geometry for {model!r}; known: {', '.join(GRIPPER_MODELS)}")
    base = GRIPPER_MODELS[model]
    if overrides is None:
        return base
    changes: dict = {k: v for k, v in vars(overrides).items() if v is not None and k != "palm_boxes"}
    if overrides.palm_boxes is not None:
        changes["palm_boxes"] = tuple((tuple(b[:3]), tuple(b[3:])) for b in overrides.palm_boxes)
    if not changes:
        return base
    return base.replaced(**changes, name=f"{base.name} (custom)")
