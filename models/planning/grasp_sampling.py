"""From dense quality, rotation and width volumes on the 40^3 grid to ranked grasps:
smooth, keep only the near-surface shell outside the target, gate the width, bound the workspace border,
non-maximum suppression, threshold (or rank every local maximum), poses in the task frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from targo.core.workspace import Workspace
from targo.models.planning.grasp import Grasp


@dataclass(frozen=True)
class SamplingConfig:
    """What may become a grasp. The physical bounds are in metres, so a 0.7 m cell (the paper's) gets the same
    gripper widths, border and table clearance as the 0.3 m sim; smoothing and NMS act on the network's
    40^3 grid and stay in voxels. Lengths become whole voxel steps by rounding (`voxel_steps`)."""

    sigma: float = 1.0  # voxels, Gaussian smoothing of the quality volume
    threshold: float = 0.9
    force_best: bool = True  # the local maxima below the threshold too (ranked after those above it)
    nms_size: int = 4  # voxels
    width_range: tuple = (0.0099, 0.0699)  # metres the gripper can close to (TARGO's 0.033-0.233 of 0.3 m)
    border: float = 0.015  # metres kept free at each x and y face of the workspace
    clearance: float = 0.0025  # metres: grasp centres at least this far above the table
    target_out_th: float = 0.15  # completed-target TSDF: > this is outside (TARGO; GIGA used 0.5)
    dilation: float = 0.015  # metres the target's shell is grown by (0: none)
    hull_trunc: float = 0.03  # metres: TARGO-Net's completed-hull TSDF truncation, the shell's base width
    max_grasps: int = 50


def voxel_steps(length: float, voxel: float) -> int:
    """A length in metres as whole voxels (rounded: 0.015 m is 2 voxels of 7.5 mm, 1 of 17.5 mm)."""
    return int(round(length / voxel))


def target_shell(target_tsdf: np.ndarray, out_th: float = 0.15, iterations: int = 2) -> np.ndarray:
    """Where grasp centres may be: outside the target (tsdf > out_th) and within `iterations` dilations of it,
    never through its inside (1e-3 < tsdf < out_th): the near-surface external region."""
    outside = target_tsdf > out_th
    inside = (target_tsdf > 1e-3) & (target_tsdf < out_th)
    if iterations <= 0:  # scipy's iterations=0 would dilate until nothing changes: all connected free space
        return outside & ~inside
    return ndimage.binary_dilation(outside, iterations=iterations, mask=~inside)


def hull_tsdf(points_task: np.ndarray, size: float, resolution: int = 40, trunc_voxels: int = 4) -> np.ndarray:
    """The TSDF grid (Open3D's convention: (tsdf + 1) / 2 within the truncation, 0 beyond it on both sides)
    of the convex hull of a completed target cloud, at the voxel centres. Objects of the workspace's size are
    nearly convex at this resolution; the alpha shape TARGO uses (alpha = 0.5 m) is the hull here.

    The signed distance is the largest of the hull's plane distances: exact inside and along the faces,
    a lower bound near edges and corners outside.
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points_task, float)
    voxel = size / resolution
    trunc = trunc_voxels * voxel
    grid = np.zeros((resolution,) * 3, np.float32)
    # only voxels within the truncation of the hull's box can be nonzero
    lo = np.clip(np.floor((pts.min(axis=0) - trunc) / voxel).astype(int), 0, resolution)
    hi = np.clip(np.ceil((pts.max(axis=0) + trunc) / voxel).astype(int) + 1, 0, resolution)
    if np.any(hi <= lo):
        return grid
    axes = [(np.arange(a, b) + 0.5) * voxel for a, b in zip(lo, hi)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    try:
        eq = ConvexHull(pts).equations  # (F, 4): n . x + d <= 0 inside, |n| = 1
    except (QhullError, ValueError):  # a flat or collinear cloud (an untrained completion's): joggled
        try:
            eq = ConvexHull(pts, qhull_options="QJ").equations
        except (QhullError, ValueError):  # fewer than 4 distinct points: no hull, no shell
            return grid
    sdf = (centres @ eq[:, :3].T + eq[:, 3]).max(axis=1)
    values = np.where(np.abs(sdf) < trunc, (np.clip(sdf / trunc, -1, 1) + 1) / 2, 0.0)
    grid[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = values.reshape([b - a for a, b in zip(lo, hi)])
    return grid


def observed_target_shell(grid_targ: np.ndarray, iterations: int = 2) -> np.ndarray:
    """GIGA and VGN in TARGO (no completion): within `iterations` dilations of the observed target voxels
    (0: those voxels only)."""
    if iterations <= 0:  # scipy's iterations=0 would dilate until nothing changes
        return grid_targ > 0
    return ndimage.binary_dilation(grid_targ > 0, iterations=iterations)


def prepare_quality(
    qual: np.ndarray,
    width: np.ndarray,
    valid: np.ndarray | None,
    cfg: SamplingConfig = SamplingConfig(),
    workspace: Workspace = Workspace(),
) -> np.ndarray:
    """The quality volume after smoothing, the target mask, the width gate (`width` in units of the workspace
    size, the gate in metres) and the border bounds."""
    q = ndimage.gaussian_filter(np.asarray(qual, np.float64), sigma=cfg.sigma, mode="nearest")
    if valid is not None:
        q[~valid] = 0.0
    w = np.asarray(width) * workspace.size
    q[(w < cfg.width_range[0]) | (w > cfg.width_range[1])] = 0.0
    q[~inside_bounds(workspace, cfg, q.shape[0])] = 0.0
    return q


def inside_bounds(
    workspace: Workspace = Workspace(), cfg: SamplingConfig = SamplingConfig(), resolution: int = 40
) -> np.ndarray:
    """Voxels off the workspace's x and y borders and above the table: the only grasp centres allowed. A grasp
    at voxel (i, j, k) sits at (i, j, k) * voxel, so k * voxel >= table_z + clearance."""
    voxel = workspace.size / resolution
    keep = np.ones((resolution,) * 3, bool)
    b = voxel_steps(cfg.border, voxel)
    if b:
        keep[:b], keep[-b:], keep[:, :b], keep[:, -b:] = False, False, False, False
    k_min = int(np.ceil((workspace.table_z + cfg.clearance) / voxel - 1e-6))
    keep[:, :, : max(k_min, 0)] = False
    return keep


def why_no_grasp(
    width: np.ndarray, valid: np.ndarray | None, cfg: SamplingConfig, workspace: Workspace, default: str
) -> str:
    """Why `select_grasps` found nothing: `default`, or, when every allowed voxel's width is outside the
    gripper's range, that and the widths seen (weights trained for another workspace size predict widths in
    its units: a 0.3 m network in a 0.7 m cell asks for 10-27 cm)."""
    keep = inside_bounds(workspace, cfg, width.shape[0])
    if valid is not None:
        keep &= valid
    w = np.asarray(width)[keep] * workspace.size
    lo, hi = cfg.width_range
    if w.size and not np.any((w >= lo) & (w <= hi)):
        return (
            f"every width outside the gripper's {100 * lo:.1f}-{100 * hi:.1f} cm (median {100 * np.median(w):.1f} "
            f"cm; weights trained for another workspace size?)"
        )
    return default


def select_grasps(
    qual: np.ndarray,
    rot: np.ndarray,
    width: np.ndarray,
    workspace: Workspace,
    valid: np.ndarray | None = None,
    cfg: SamplingConfig = SamplingConfig(),
) -> list[Grasp]:
    """Ranked grasps from (R, R, R) quality, (R, R, R, 4) quaternions (x, y, z, w) and (R, R, R) widths in
    units of the workspace size. A grasp at voxel (i, j, k) sits at (i, j, k) * voxel (the grid's
    convention), in the task frame."""
    R, size = qual.shape[0], workspace.size
    q = prepare_quality(qual, width, valid, cfg, workspace)
    # local maxima (NMS), best first; with force_best those below the threshold follow those above it, so a
    # grasp refused by the collision check has a next one
    keep = (q > (0.0 if cfg.force_best else cfg.threshold)) & (q == ndimage.maximum_filter(q, size=cfg.nms_size))
    idx = np.argwhere(keep)
    scores = q[tuple(idx.T)]
    order = np.argsort(-scores, kind="stable")[: cfg.max_grasps]
    voxel = size / R
    grasps = []
    for n in order:
        i, j, k = idx[n]
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(rot[i, j, k]).as_matrix()
        T[:3, 3] = np.array([i, j, k], float) * voxel
        grasps.append(Grasp(T, float(width[i, j, k]) * size, float(scores[n]), {"voxel": (int(i), int(j), int(k))}))
    return grasps


def query_mask(
    valid: np.ndarray | None,
    cfg: SamplingConfig = SamplingConfig(),
    workspace: Workspace = Workspace(),
    resolution: int = 40,
) -> np.ndarray:
    """The voxels whose raw quality can change the selected grasps: those that survive the target mask and
    the border bounds, grown by the smoothing kernel's reach (gaussian_filter truncates at 4 sigma, a cube).
    Querying only these and leaving the rest at zero gives exactly the same grasps."""
    keep = inside_bounds(workspace, cfg, resolution)
    if valid is not None:
        keep &= np.asarray(valid, bool)
    reach = int(4.0 * cfg.sigma + 0.5)
    return ndimage.binary_dilation(keep, structure=np.ones((3, 3, 3), bool), iterations=reach) if keep.any() else keep
