"""From an RGB-D frame to what the planners use: back-projected clouds in the task frame, cropped to the
workspace, with the table left out of the scene cloud (it is modelled as a plane)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from targo.core.geometry import transform_points
from targo.core.gripper import GripperGeometry
from targo.core.workspace import Workspace
from targo.drivers.base import Intrinsics, RGBDFrame


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame directions with z = 1 for every pixel centre."""
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], axis=-1)


def backproject(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame points; pixels without a depth reading come out at the origin."""
    return pixel_rays(intr) * depth[..., None]


def task_points(depth: np.ndarray, intr: Intrinsics, T_task_cam: np.ndarray) -> np.ndarray:
    """(H, W, 3) task-frame point of every pixel (NaN where depth is missing or not finite)."""
    pts = backproject(np.nan_to_num(depth, nan=0.0), intr).reshape(-1, 3)
    out = transform_points(T_task_cam, pts).reshape(depth.shape + (3,))
    out[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return out


def object_pixels(points_task: np.ndarray, workspace: Workspace, above_table: float = 0.004) -> np.ndarray:
    """Pixels whose point lies inside the workspace and above the table: where objects can be."""
    p = points_task.reshape(-1, 3)
    ok = np.isfinite(p).all(axis=1)
    inside = np.zeros(len(p), bool)
    inside[ok] = workspace.contains(p[ok]) & (p[ok, 2] > workspace.table_z + above_table)
    return inside.reshape(points_task.shape[:2])


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the mean) per occupied voxel: keeps clouds small and their density even. The voxels come
    out in lexicographic order of their (i, j, k) index; each voxel's index is packed into one integer, so the
    sort is a one-dimensional one (several times faster than `np.unique(axis=0)`, the same result)."""
    if len(points) == 0:
        return points.reshape(0, 3)
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(float))) < 2.0**62:
        packed = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(packed, return_inverse=True, return_counts=True)
    else:  # a cloud too spread out for one integer per voxel
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.ravel()
    sums = np.column_stack([np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(3)])
    return sums / counts[:, None]


def largest_cluster(points: np.ndarray, voxel: float = 0.005) -> np.ndarray:
    """The biggest 26-connected group of points on a `voxel` grid: drops the flying pixels a mask picks up at
    depth edges (they float behind or in front of the object)."""
    from scipy import ndimage

    if len(points) < 3:
        return points
    keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    grid = np.zeros(keys.max(axis=0) + 1, bool)
    grid[tuple(keys.T)] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3)))
    if n <= 1:
        return points
    point_labels = labels[tuple(keys.T)]
    biggest = np.bincount(point_labels)[1:].argmax() + 1
    return points[point_labels == biggest]


def drop_isolated(points: np.ndarray, radius: float = 0.01, min_neighbours: int = 5) -> np.ndarray:
    """The points with at least `min_neighbours` others within `radius`: a surface seen by the camera keeps
    dozens, the flying pixels a depth camera leaves between a near and a far surface keep a few, and they
    would stop a grasp as surely as a real object."""
    from scipy.spatial import cKDTree

    if len(points) <= min_neighbours:
        return points.reshape(-1, 3)
    counts = cKDTree(points).query_ball_point(points, radius, return_length=True) - 1
    return points[counts >= min_neighbours]


def fuse_frames(frames: list[RGBDFrame], min_valid: float = 0.5) -> RGBDFrame:
    """Several frames of the static side camera as one: each pixel's median depth over the frames that read
    it (the noise falls about as 1/sqrt(N), and a flying pixel seen in one frame is outvoted), no reading
    where fewer than `min_valid` of the frames had one; the colour, intrinsics, time and truth of the last."""
    if len(frames) == 1:
        return frames[0]
    depth = np.stack([np.where(f.depth > 0, f.depth, np.nan) for f in frames]).astype(np.float32)
    valid = np.isfinite(depth).sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "All-NaN slice": those pixels are cleared below
        fused = np.nanmedian(depth, axis=0)
    fused[valid < max(1, int(np.ceil(min_valid * len(frames))))] = 0.0
    last = frames[-1]
    return replace(last, depth=fused.astype(np.float32))


@dataclass
class Observation:
    """One capture, made ready for planning. Clouds are in the task frame (metres); `hand` is the cell's
    gripper, the one every planner plans for."""

    frame: RGBDFrame
    T_task_cam: np.ndarray
    workspace: Workspace
    points_task: np.ndarray  # (H, W, 3), NaN where there is no reading
    object_mask: np.ndarray  # (H, W) bool: in the workspace, above the table
    target_mask: np.ndarray  # (H, W) bool
    scene_cloud: np.ndarray  # (N, 3): every object point, target included
    target_cloud: np.ndarray  # (M, 3)
    hand: GripperGeometry  # the cell's gripper: the collision check and the width gate plan for it


def observe(
    frame: RGBDFrame,
    T_task_cam: np.ndarray,
    workspace: Workspace,
    target_mask: np.ndarray | None = None,
    voxel: float = 0.003,
    isolated: bool = False,
    *,
    hand: GripperGeometry,
) -> Observation:
    """Back-project the frame; `target_mask` (from the segmenter) selects the target's points. With
    `isolated` the scene cloud (which every grasp's collision check reads) drops isolated points. `hand`: the
    cell's gripper (its driver's `geometry`)."""
    pts = task_points(frame.depth, frame.intrinsics, T_task_cam)
    objects = object_pixels(pts, workspace)
    tmask = np.zeros(objects.shape, bool) if target_mask is None else (target_mask.astype(bool) & objects)
    scene = voxel_downsample(pts[objects], voxel)
    if isolated:
        scene = drop_isolated(scene)
    target = largest_cluster(voxel_downsample(pts[tmask], voxel / 1.5))
    return Observation(frame, T_task_cam, workspace, pts, objects, tmask, scene, target, hand)


def with_target(obs: Observation, target_mask: np.ndarray, voxel: float = 0.003) -> Observation:
    """The same view with another target: what `observe` returns for `target_mask` (and `voxel`), without
    back-projecting the frame again (the labeller asks for every object of a view in turn)."""
    tmask = target_mask.astype(bool) & obs.object_mask
    target = largest_cluster(voxel_downsample(obs.points_task[tmask], voxel / 1.5))
    return replace(obs, target_mask=tmask, target_cloud=target)
