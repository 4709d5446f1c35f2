"""The occlusion level of a target: the fraction of it that the camera would see alone but cannot see in
the scene (paper §3; `targo.core.levels.occlusion_level`).
The simulator's exact OL is `targo.drivers.sim.truth.SimTruth.occlusion_levels`; this module estimates it
from what a camera sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from targo.core.geometry import transform_points
from targo.core.levels import occlusion_level
from targo.models.perception.clouds import largest_cluster, object_pixels, pixel_rays, task_points
from targo.models.perception.segmentation import SegmentationError


def occlusion_from_segmentation(seg_scene: np.ndarray, seg_alone: np.ndarray, target_id: int) -> float:
    """Exact OL from the scene's segmentation and the target-alone segmentation of the same camera."""
    return occlusion_level(int((seg_scene == target_id).sum()), int((seg_alone == target_id).sum()))


# How much target hides behind each pixel of outline it shares with a nearer object, metres. Fitted (one
# parameter, least mean absolute error) on simulated scenes of training objects, never the test objects:
# `python benchmarks/occlusion_estimate.py --fit` (README, "Occlusion estimate").
OCCLUDED_EXTENT = 0.0108


@dataclass
class OcclusionEstimate:
    """OL estimated from what the camera sees: `visible` target pixels, `hidden` pixels where the target's
    estimated shape projects but something nearer is seen instead."""

    level: float
    visible: int
    hidden: int
    method: str
    hidden_shape: int = 0  # the shape's count
    outline_px: float = 0.0  # outline pixels shared with nearer objects
    depth: float = 0.0  # the target's median depth, metres

    def with_extent(self, occluded_extent: float, fx: float) -> float:
        """The OL this estimate gives with another `occluded_extent` (for fitting it)."""
        hidden = max(self.hidden_shape, round(self.outline_px * occluded_extent * fx / self.depth))
        return occlusion_level(self.visible, self.visible + hidden)

    @property
    def projected(self) -> int:
        return self.visible + self.hidden


def target_proxy(points_task: np.ndarray, table_z: float):
    """The target's shape before completion exists: the convex hull of its visible points and the same points
    dropped onto the table (objects stand on the table; the camera sees their tops and fronts)."""
    import open3d as o3d

    p = np.asarray(points_task, float)
    floor = p.copy()
    floor[:, 2] = table_z
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate([p, floor])))
    hull, _ = cloud.compute_convex_hull(joggle_inputs=True)
    return hull


def estimate_occlusion(
    depth: np.ndarray,
    intr,
    T_task_cam: np.ndarray,
    target_mask: np.ndarray,
    workspace,
    shape=None,
    tolerance: float = 0.01,
    min_points: int = 25,
    occluded_extent: float = OCCLUDED_EXTENT,
) -> OcclusionEstimate:
    """OL = 1 - visible / (visible + hidden), from what the camera sees.

    hidden is the larger of two counts:
    - shape: the pixels the target's shape covers where the camera sees something more than `tolerance` m
      nearer. The shape is `shape` (an Open3D TriangleMesh in the task frame, e.g. a completed target) or the
      hull of `target_proxy` (the visible cloud extruded to the table): it finds what is hidden below the
      visible part. Pixels it covers where the camera sees past it, or nothing, are not counted.
    - outline: where the target's outline runs along a nearer object, the target goes on behind it; each
      outline pixel there is taken to hide `occluded_extent` m of target (in pixels at the target's depth).
      This finds what is hidden beside the visible part, which the extruded hull cannot.
    """
    import open3d as o3d
    from scipy import ndimage

    mask = np.asarray(target_mask, bool)
    pts = task_points(depth, intr, T_task_cam)
    valid = np.isfinite(pts).all(axis=-1)
    visible_pts = pts[mask & valid]
    if len(visible_pts) < min_points:
        raise SegmentationError(
            f"the target mask has {len(visible_pts)} pixels with depth; at least {min_points} are needed"
        )
    method = "given shape"
    if shape is None:
        shape = target_proxy(largest_cluster(visible_pts), workspace.table_z)
        method = "hull of the visible cloud extruded to the table"
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(shape))
    dirs = transform_points(
        np.vstack([np.hstack([T_task_cam[:3, :3], np.zeros((3, 1))]), [0, 0, 0, 1]]), pixel_rays(intr).reshape(-1, 3)
    )  # z = 1 in the camera: the hit distance is depth
    rays = np.hstack([np.broadcast_to(T_task_cam[:3, 3], dirs.shape), dirs]).astype(np.float32)
    shape_depth = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(mask.shape)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
    hidden_shape = int((np.isfinite(shape_depth) & ~mask & (d < shape_depth - tolerance)).sum())

    band = 5  # px: the outline is counted as the occluder pixels within this distance of the mask
    dist, (iy, ix) = ndimage.distance_transform_edt(~mask, return_indices=True)
    nearer = (dist <= band) & ~mask & object_pixels(pts, workspace) & (d < d[iy, ix] - tolerance)
    z = float(np.median(d[mask & np.isfinite(d)]))
    outline = nearer.sum() / band
    hidden_outline = int(round(outline * occluded_extent * intr.fx / z))
    hidden = max(hidden_shape, hidden_outline)
    if hidden_outline > hidden_shape:
        method = "outline along nearer objects"
    visible = int(mask.sum())
    return OcclusionEstimate(
        occlusion_level(visible, visible + hidden), visible, hidden, method, hidden_shape, float(outline), z
    )
