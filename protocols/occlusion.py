"""The occlusion level of a target: the fraction of it that the camera would see alone but cannot see in
the scene (paper §3; sim_pipeline.md §1.6 gives the code's meaning).

    OL = 1 - (target pixels visible in the scene) / (target pixels when the target alone is rendered)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def occlusion_level(visible_pixels: int, alone_pixels: int) -> float:
    """OL from the two pixel counts; a target the camera cannot see even alone has no OL (raises)."""
    if alone_pixels <= 0:
        raise ValueError("the target is not in view even alone")
    return float(np.clip(1.0 - visible_pixels / alone_pixels, 0.0, 1.0))


def occlusion_from_segmentation(seg_scene: np.ndarray, seg_alone: np.ndarray, target_id: int) -> float:
    """Exact OL from the scene's segmentation and the target-alone segmentation of the same camera."""
    return occlusion_level(int((seg_scene == target_id).sum()), int((seg_alone == target_id).sum()))


def sim_occlusion_levels(world, uids: list[int] | None = None, min_visible: int = 0) -> dict[int, float]:
    """Exact OL of every object (or `uids`) in a SimWorld scene, from its current state. Objects showing fewer
    than `min_visible` pixels are left out (and cost no target-alone render)."""
    _, _, seg = world.render()
    out = {}
    for uid in uids if uids is not None else list(world.bodies):
        visible = int((seg == uid).sum())
        if visible < min_visible:
            continue
        alone = int((world.render_alone(uid) == uid).sum())
        if alone > 0:
            out[uid] = occlusion_level(visible, alone)
    return out


@dataclass
class OcclusionEstimate:
    """OL estimated from what the camera sees: `visible` target pixels, `hidden` pixels where the target's
    estimated shape projects but something nearer is seen instead."""

    level: float
    visible: int
    hidden: int
    method: str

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


def estimate_occlusion(depth: np.ndarray, intr, T_task_cam: np.ndarray, target_mask: np.ndarray, table_z: float,
                       shape=None, tolerance: float = 0.01, min_points: int = 25) -> OcclusionEstimate:
    """OL = 1 - visible / projected, where projected counts the visible target pixels plus the pixels the
    target's shape (`shape`: an Open3D TriangleMesh in the task frame, e.g. a completed target; by default the
    hull of `target_proxy`) covers and where the camera sees something more than `tolerance` m nearer.
    Pixels the shape covers but where the camera sees past it, or sees nothing, are not counted: there the
    shape is wrong, not the target hidden."""
    import open3d as o3d

    from targo.geometry import transform_points
    from targo.models.perception import largest_cluster, pixel_rays, task_points
    from targo.models.segmentation import SegmentationError

    mask = np.asarray(target_mask, bool)
    pts = task_points(depth, intr, T_task_cam)
    valid = np.isfinite(pts).all(axis=-1)
    visible_pts = pts[mask & valid]
    if len(visible_pts) < min_points:
        raise SegmentationError(f"the target mask has {len(visible_pts)} pixels with depth; at least {min_points} are needed")
    method = "given shape"
    if shape is None:
        shape = target_proxy(largest_cluster(visible_pts), table_z)
        method = "visible cloud extruded to the table (hull)"
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(shape))
    dirs = transform_points(np.vstack([np.hstack([T_task_cam[:3, :3], np.zeros((3, 1))]), [0, 0, 0, 1]]),
                            pixel_rays(intr).reshape(-1, 3))  # z = 1 in the camera: the hit distance is depth
    rays = np.hstack([np.broadcast_to(T_task_cam[:3, 3], dirs.shape), dirs]).astype(np.float32)
    shape_depth = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(mask.shape)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
    hidden = np.isfinite(shape_depth) & ~mask & (d < shape_depth - tolerance)
    visible = int(mask.sum())
    return OcclusionEstimate(occlusion_level(visible, visible + int(hidden.sum())), visible, int(hidden.sum()), method)
