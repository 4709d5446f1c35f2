"""Grasps and the hand collision check the planners share; the gripper itself is the cell's
`targo.core.gripper.GripperGeometry` (the Observation carries it), passed to every function here.

Grasp frame (VGN/GIGA/TARGO): origin at the TCP between the finger bases, +z the approach direction, the
fingers close along +-y and reach the hand's `finger_depth` along +z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from targo.core.geometry import invert, pose, transform_points
from targo.core.gripper import GripperGeometry

APPROACH_DISTANCE = 0.05  # pre-grasp: backed off along -z


@dataclass
class Grasp:
    """A ranked grasp in the task frame: pose, expected finger opening at contact, and a score in [0, 1]."""

    T_task_grasp: np.ndarray
    width: float
    score: float
    info: dict = field(default_factory=dict)

    def flipped(self) -> Grasp:
        """The same grasp turned by pi about its approach axis (parallel-jaw symmetry)."""
        T = self.T_task_grasp @ pose(Rotation.from_euler("z", np.pi))
        return Grasp(T, self.width, self.score, dict(self.info))

    def pre_grasp(self, distance: float = APPROACH_DISTANCE) -> np.ndarray:
        return self.T_task_grasp @ pose(translation=(0, 0, -distance))


def gripper_boxes(hand: GripperGeometry, swept: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The open hand's boxes (min xyz, max xyz) in the grasp frame, the two fingers first, extended back along
    -z by `swept` (the approach stroke)."""
    out = []
    for lo, hi in (*hand.finger_boxes(), *hand.palm()):
        lo = lo.copy()
        lo[2] -= swept
        out.append((lo, hi))
    return out


def points_in_boxes(points_grasp: np.ndarray, boxes, margin: float = 0.0) -> np.ndarray:
    """Mask of grasp-frame points inside any of the boxes (grown by margin). The points outside the boxes'
    joint bounds are set aside with one test first: they are most of a scene, and inside no box."""
    lo_all = np.min([lo for lo, _ in boxes], axis=0) - margin
    hi_all = np.max([hi for _, hi in boxes], axis=0) + margin
    near = np.flatnonzero(_within(points_grasp, lo_all, hi_all))
    hit = np.zeros(len(points_grasp), bool)
    sub = points_grasp[near]
    for lo, hi in boxes:
        hit[near] |= _within(sub, lo - margin, hi + margin)
    return hit


def _within(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """lo <= p <= hi in every coordinate, a column at a time (several times faster than `np.all(axis=1)`)."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])


def points_near_boxes(points: np.ndarray, T: np.ndarray, boxes, margin: float = 0.0) -> np.ndarray:
    """The points that can lie inside the boxes (pose-`T` frame, grown by `margin`): those between the planes
    that bound them along their thinnest axis (with a hair of slack for rounding). One dot product per point
    sets most of a scene aside before the hand's frame is computed for the rest (a planner tests hundreds of
    hands against one cloud); the boxes' test on these gives the answer it gives on every point."""
    lo = np.min([lo for lo, _ in boxes], axis=0) - margin
    hi = np.max([hi for _, hi in boxes], axis=0) + margin
    axis = int(np.argmin(hi - lo))
    d = points @ T[:3, axis] - T[:3, 3] @ T[:3, axis]
    return points[(d >= lo[axis] - 1e-9) & (d <= hi[axis] + 1e-9)]


def hand_collision(
    T_task_grasp: np.ndarray,
    scene_points: np.ndarray,
    table_z: float,
    hand: GripperGeometry,
    margin: float = 0.004,
    max_hits: int = 2,
    table_clearance: float = 0.002,
) -> str | None:
    """Why the open hand and its approach stroke (APPROACH_DISTANCE back along -z) at this grasp collide,
    or None: more than `max_hits` scene points (task frame) inside its boxes grown by `margin` (a few are
    flying pixels and noise), or a box corner below the table top. The one check every planner's grasp
    passes before the arm moves."""

    boxes = gripper_boxes(hand, APPROACH_DISTANCE)
    near = points_near_boxes(np.asarray(scene_points, float).reshape(-1, 3), T_task_grasp, boxes, margin)
    pts = transform_points(invert(T_task_grasp), near)
    if points_in_boxes(pts, boxes, margin).sum() > max_hits:
        return "collides with the scene"
    corners = np.concatenate([box_corners(lo, hi) for lo, hi in boxes])
    if transform_points(T_task_grasp, corners)[:, 2].min() < table_z + table_clearance:
        return "collides with the table"
    return None


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def gripper_lines(T: np.ndarray, hand: GripperGeometry, width: float | None = None) -> list[np.ndarray]:
    """Line strips that draw the hand (fingers at `width`, default fully open, the palm, the approach stem) at
    pose T."""
    h = (hand.max_opening if width is None else width) / 2
    d = hand.finger_depth
    strips = [
        [[0, -h, d], [0, -h, 0], [0, h, 0], [0, h, d]],
        [[0, 0, 0], [0, 0, -0.04]],
    ]
    return [transform_points(T, np.array(s, float)) for s in strips]
