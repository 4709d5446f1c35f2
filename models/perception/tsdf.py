"""TSDF grids and TSDF surface clouds over the workspace, the inputs VGN, GIGA and TARGO-Net are trained on.

Conventions, kept so the published datasets and checkpoints stay usable:
the grid spans the workspace cube from the task frame's corner, `resolution`^3 voxels (40 whatever the cube's
size), voxel (i, j, k) covering [i, i+1) * voxel on each axis. Open3D's UniformTSDFVolume integrates the depth
(metres, truncated at 2 m) with the T_cam_task extrinsic and a truncation of 4 voxels; each voxel holds
(tsdf + 1) / 2, so > 0.5 is the camera's side of a surface, < 0.5 behind it, and 0 is unseen (or further than
the truncation from any surface).
"""

from __future__ import annotations

import numpy as np

from targo.core.geometry import invert, transform_points
from targo.drivers.base import Intrinsics
from targo.models.perception.clouds import backproject

TRUNC_VOXELS = 4
DEPTH_TRUNC = 2.0

# Metres: cloud points (and training grasps) this close to the workspace's x/y faces are left out, whatever
# the workspace's size (TARGO's 2 cm in its 0.3 m cell).
CROP_MARGIN = 0.02


def _clean_depth(depth: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """float32 metres with 0 where there is no reading (NaN, inf, <= 0) or outside `mask`."""
    d = np.asarray(depth, np.float32).copy()
    d[~np.isfinite(d) | (d <= 0)] = 0.0
    if mask is not None:
        d[~np.asarray(mask, bool)] = 0.0
    return d


def integrate(
    depth: np.ndarray,
    intr: Intrinsics,
    T_cam_task: np.ndarray,
    size: float,
    resolution: int = 40,
    mask: np.ndarray | None = None,
):
    """An Open3D UniformTSDFVolume over the workspace with one depth image fused in."""
    import open3d as o3d

    d = _clean_depth(depth, mask)
    vol = o3d.pipelines.integration.UniformTSDFVolume(
        length=float(size),
        resolution=int(resolution),
        sdf_trunc=TRUNC_VOXELS * float(size) / resolution,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor,
    )
    colour = o3d.geometry.Image(np.zeros(d.shape + (3,), np.uint8))
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        colour, o3d.geometry.Image(d), depth_scale=1.0, depth_trunc=DEPTH_TRUNC, convert_rgb_to_intensity=False
    )
    camera = o3d.camera.PinholeCameraIntrinsic(intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy)
    vol.integrate(rgbd, camera, np.asarray(T_cam_task, float))
    return vol


def grid_from_volume(vol, size: float, resolution: int = 40) -> np.ndarray:
    """(R, R, R) float32 grid read through extract_voxel_point_cloud (deterministic on open3d 0.19, unlike
    extract_voxel_grid): each point is a voxel centre whose colour holds (tsdf + 1) / 2."""
    cloud = vol.extract_voxel_point_cloud()
    grid = np.zeros((resolution,) * 3, np.float32)
    pts = np.asarray(cloud.points)
    if len(pts):
        idx = np.floor(pts / (size / resolution)).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < resolution), axis=1)
        grid[tuple(idx[ok].T)] = np.asarray(cloud.colors)[ok, 0]
    return grid


def tsdf_grid(
    depth: np.ndarray,
    intr: Intrinsics,
    T_cam_task: np.ndarray,
    size: float,
    resolution: int = 40,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """The (R, R, R) grid of one depth image (only the `mask` pixels, when given)."""
    return grid_from_volume(integrate(depth, intr, T_cam_task, size, resolution, mask), size, resolution)


def surface_points(
    depth: np.ndarray,
    intr: Intrinsics,
    T_cam_task: np.ndarray,
    size: float,
    resolution: int = 40,
    mask: np.ndarray | None = None,
    crop: tuple | None = None,
) -> np.ndarray:
    """(M, 3) float32 task-frame points on the TSDF's zero crossing (TARGO's pc_scene / pc_targ), cropped to
    `crop` = (low, high) corners when given."""
    return _surface(integrate(depth, intr, T_cam_task, size, resolution, mask), crop)


def _surface(vol, crop: tuple | None) -> np.ndarray:
    pts = np.asarray(vol.extract_point_cloud().points, np.float32)
    if crop is not None and len(pts):
        lo, hi = np.asarray(crop[0]), np.asarray(crop[1])
        pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    return pts.reshape(-1, 3)


def normalize(points: np.ndarray, size: float) -> np.ndarray:
    """Task-frame metres to the models' [-0.5, 0.5]^3 (p / size - 0.5)."""
    return np.asarray(points) / size - 0.5


def denormalize(points: np.ndarray, size: float) -> np.ndarray:
    return (np.asarray(points) + 0.5) * size


def resample(points: np.ndarray, n: int = 2048) -> np.ndarray:
    """Exactly `n` points: farthest-point sampling when there are more, the last point repeated when fewer
    (how the point-based TARGO models pad their inputs)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros((n, 3))
    if len(pts) > n:
        import open3d as o3d

        _, first = np.unique(pts, axis=0, return_index=True)  # repeated points (padding) count once
        pts = pts[np.sort(first)]
        if len(pts) > n:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            pts = np.asarray(cloud.farthest_point_down_sample(n).points)
    if len(pts) < n:
        pts = np.concatenate([pts, np.repeat(pts[-1:], n - len(pts), axis=0)])
    return pts[:n]


def model_inputs(
    depth: np.ndarray,
    intr: Intrinsics,
    T_cam_task: np.ndarray,
    size: float,
    target_mask: np.ndarray,
    scene_mask: np.ndarray | None = None,
    table_z: float = 0.05,
    resolution: int = 40,
    n_points: int = 2048,
    scene: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """What the models read, named as in the TARGO dataset:

    grid_scene (the whole depth image, table included), grid_targ (the target's pixels), pc_scene and pc_targ
    (TSDF surface points of the scene's and the target's pixels, cropped to the workspace above the table),
    pc_depth_targ (the target's pixels back-projected, resampled to `n_points`). Task frame, metres.
    `scene`: this view's `scene_inputs`, when several targets of one view are asked for.
    """

    scene = scene_inputs(depth, intr, T_cam_task, size, scene_mask, table_z, resolution) if scene is None else scene
    target_mask = np.asarray(target_mask, bool)
    vol = integrate(depth, intr, T_cam_task, size, resolution, target_mask)  # one volume: grid and surface
    out = {
        "grid_scene": scene["grid_scene"],
        "grid_targ": grid_from_volume(vol, size, resolution),
        "pc_scene": scene["pc_scene"],
        "pc_targ": _surface(vol, _crop(size, table_z)),
    }
    d = _clean_depth(depth, target_mask)
    cam = backproject(d, intr)[d > 0]
    out["pc_depth_targ"] = resample(transform_points(invert(T_cam_task), cam), n_points)
    return out


def scene_inputs(
    depth: np.ndarray,
    intr: Intrinsics,
    T_cam_task: np.ndarray,
    size: float,
    scene_mask: np.ndarray | None = None,
    table_z: float = 0.05,
    resolution: int = 40,
) -> dict[str, np.ndarray]:
    """The part of `model_inputs` that is the same for every target of a view: grid_scene and pc_scene."""
    return {
        "grid_scene": tsdf_grid(depth, intr, T_cam_task, size, resolution),
        "pc_scene": surface_points(depth, intr, T_cam_task, size, resolution, scene_mask, _crop(size, table_z))
        if scene_mask is not None
        else np.zeros((0, 3), np.float32),
    }


def _crop(size: float, table_z: float) -> tuple:
    """The workspace above the table, less the crop margin at its sides."""
    margin = CROP_MARGIN
    return ((margin, margin, table_z + 0.005), (size - margin, size - margin, size))
