"""The parallel-jaw gripper's geometry, written down once: the planners' collision check, the labeller's
pre-rejection, the free-floating hand that datagen and the benchmark execute grasps with, and the recording's
hand outline all read it, so the planner's and the labeller's hand cannot drift apart.

Grasp frame (VGN/GIGA/TARGO): origin at the TCP between the finger bases, +z the approach, the fingers close
along +-y and reach `finger_depth` along +z. Boxes are (min xyz, max xyz) in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass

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


PANDA_HAND = GripperGeometry()
