"""Rejecting grasp candidates the simulation would certainly fail, before simulating them.

datagen labels a candidate by executing it (`targo.drivers.sim.hand.execute_grasp`): the open hand must be
free at the pre-grasp and on its approach, and a success needs the fingers to close on the target. Two
geometric tests against the objects' exact solids (`targo.drivers.sim.objects.contains`) decide some
candidates without the physics:

- **collides**: a point of an object's solid lies inside the open hand's boxes swept along the approach
  *shrunk* by `margin`, or a shrunk box dips below the table top. The hand would penetrate it, and the
  simulation reports a contact before that, so it fails at the pre-grasp or on the way in. The last `tail`
  of the stroke is left out: the simulated hand lags its target and settles onto the grasp pose without a
  contact check, so a touch there only pushes the object (measured: grasps that succeed with the palm or a
  fingertip up to 6 mm into where the object stood).
- **empty**: no point of the target lies within `reach` of the fingers' closing sweep. The fingers close on
  nothing to a width below 10 % of the opening, the simulation's "nothing held".

Both err on the side of simulating: a thin intersection between grid points, or a solid only near the
fingers, is left to the physics. The solids are sampled as a shell of grid points (`spacing`) inside each
object's surface, once per object pose. Objects without an analytic solid (URDF meshes) disable the filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from targo.core.geometry import invert, transform_points
from targo.core.gripper import GripperGeometry
from targo.drivers.sim.objects import ObjectSpec, contains
from targo.models.planning.grasp import APPROACH_DISTANCE, box_corners, points_in_boxes, points_near_boxes


def _half_extents(spec: ObjectSpec) -> np.ndarray | None:
    if spec.shape == "box":
        return np.asarray(spec.dims, float) / 2
    if spec.shape == "cylinder":
        r, h = spec.dims
        return np.array([r, r, h / 2], float)
    if spec.shape == "prism":
        _, radius, height = spec.dims
        return np.array([radius, radius, height / 2], float)
    return None


def solid_shell(spec: ObjectSpec, spacing: float = 0.002, depth: int = 2) -> np.ndarray | None:
    """Grid points (object frame, `spacing` apart) inside the solid and within `depth` grid steps of its
    surface; None for a shape without an analytic solid. A box meets the hand only through its shell, so
    the interior is left out (fewer points to test per candidate)."""
    half = _half_extents(spec)
    if half is None:
        return None
    axes = [np.arange(-h - spacing, h + 1.5 * spacing, spacing) for h in half]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    inside = contains(spec, grid.reshape(-1, 3)).reshape(grid.shape[:3])
    shell = inside & ~ndimage.binary_erosion(inside, iterations=depth)
    return grid[shell]


def hand_boxes(
    hand: GripperGeometry, tail: float = 0.0
) -> tuple[list[tuple[np.ndarray, np.ndarray]], tuple[np.ndarray, np.ndarray]]:
    """The open hand's boxes swept along the approach (grasp frame) from the pre-grasp to `tail` short of the
    grasp, and the box the fingers sweep while closing."""
    swept = []
    for lo, hi in (*hand.finger_boxes(), *hand.palm()):
        lo, hi = lo.copy(), hi.copy()
        lo[2] -= APPROACH_DISTANCE
        hi[2] -= tail
        swept.append((lo, hi))
    return swept, hand.closing_box()


@dataclass
class Scene:
    """The solids a candidate can meet: every object's shell in the world frame, the target's apart."""

    target: np.ndarray
    obstacles: np.ndarray  # every object's shell points, the target's included
    table_z: float = 0.0


def scene_solids(
    specs_and_poses: list[tuple[ObjectSpec, np.ndarray]],
    target_index: int,
    table_z: float = 0.0,
    shells: dict | None = None,
) -> Scene | None:
    """A Scene of objects (spec, world pose of its body frame); None when one has no analytic solid.
    `shells` caches the object-frame shells by spec (they do not depend on the pose)."""
    shells = {} if shells is None else shells
    world_pts = []
    for spec, T in specs_and_poses:
        if spec not in shells:
            shells[spec] = solid_shell(spec)
        shell = shells[spec]
        if shell is None:
            return None
        world_pts.append(transform_points(T, shell))
    return Scene(world_pts[target_index], np.concatenate(world_pts), table_z)


class CandidateFilter:
    """Decides `reject(scene, T_world_grasp)`: "collides", "empty" or None (passed: simulate it), and counts its
    verdicts. With `audit` the caller simulates every candidate anyway and counts in
    `counts["rejected_but_succeeded"]` the rejected ones that succeed (the check against the physics)."""

    def __init__(
        self,
        hand: GripperGeometry,
        margin: float = 0.0015,
        reach: float = 0.005,
        tail: float = 0.012,
        audit: bool = False,
    ):
        self.swept, self.closing = hand_boxes(hand, tail)
        self.margin, self.reach, self.audit = margin, reach, audit
        self.counts = {"collides": 0, "empty": 0, "passed": 0, "rejected_but_succeeded": 0}

    def reject(self, scene: Scene, T_world_grasp: np.ndarray) -> str | None:
        why = self._verdict(scene, T_world_grasp)
        self.counts[why or "passed"] += 1
        return why

    def _verdict(self, scene: Scene, T: np.ndarray) -> str | None:
        T_inv = invert(T)
        m = self.margin
        corners = np.concatenate([box_corners(lo + m, hi - m) for lo, hi in self.swept])
        if transform_points(T, corners)[:, 2].min() < scene.table_z - m:
            return "collides"
        # the boxes shrunk by the margin (a negative growth)
        obstacles = points_near_boxes(scene.obstacles, T, self.swept, -m)
        if points_in_boxes(transform_points(T_inv, obstacles), self.swept, -m).any():
            return "collides"
        target = points_near_boxes(scene.target, T, [self.closing], self.reach)
        if not points_in_boxes(transform_points(T_inv, target), [self.closing], self.reach).any():
            return "empty"
        return None
