"""The learned planners' input grid, placed around the target: a cube of the size the network was trained at,
wherever the target stands in a cell of any size.

A network sees a 40^3 grid. Stretched over a 0.7 m cell its voxels are 17.5 mm instead of the 7.5 mm it was
trained on, and its widths (in units of the grid) come out 2.3x too wide. TARGO is target-driven, so the
planner only needs a fine grid around the target: the cube is centred on the target's observed cloud in x and
y, kept inside the workspace where the target sits near an edge, and its table at the height the network was
trained with. Planning runs in the cube's frame on an Observation re-expressed there; the grasps come back in
the task frame. Scene points outside the cube still count in every grasp's collision check: the cube's
Observation keeps the whole scene cloud.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from targo.core.errors import TargoError
from targo.core.geometry import invert
from targo.core.workspace import Workspace
from targo.models.perception.clouds import Observation, object_pixels
from targo.models.planning.grasp import Grasp


@dataclass(frozen=True)
class PlanningGrid:
    """The cube a network was trained on: its side, the table's height in it, voxels per side."""

    size: float = 0.30
    table_z: float = 0.05
    resolution: int = 40

    def to_dict(self) -> dict:
        return {"size": self.size, "table_z": self.table_z, "resolution": self.resolution}

    @classmethod
    def from_meta(cls, meta: dict) -> PlanningGrid:
        """The grid a checkpoint records (`meta["grid"]`); a file without one was trained in the 0.3 m sim
        cell, as the authors' published weights were."""
        g = meta.get("grid") if isinstance(meta, dict) else None
        if not isinstance(g, dict):
            return cls()
        try:
            grid = cls(float(g["size"]), float(g["table_z"]), int(g.get("resolution", 40)))
        except (KeyError, TypeError, ValueError):
            return cls()
        ok = 0.05 <= grid.size <= 2.0 and 0.0 <= grid.table_z < grid.size and 8 <= grid.resolution <= 256
        return grid if ok else cls()


class TargetTooLarge(TargoError):
    """The target does not fit in the planner's grid (the message says by how much)."""


def place_grid(target_cloud: np.ndarray, workspace: Workspace, grid: PlanningGrid) -> np.ndarray:
    """T_task_grid: the grid's corner in the task frame, a pure translation. Centred on the target's x/y
    extent, shifted to stay inside the workspace (centred on it when the workspace is the smaller), its table
    on the cell's table. Where the workspace is the grid (the sim's 0.3 m cell) it is the identity.

    Raises TargetTooLarge when the target spans more than the grid in x or y."""
    pts = np.asarray(target_cloud, float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    corner = np.zeros(3)
    if len(pts):
        lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
        span = float((hi - lo).max())
        if span > grid.size:
            raise TargetTooLarge(f"the target spans {span:.2f} m, more than the planner's {grid.size:.2f} m grid")
        corner[:2] = (lo + hi) / 2 - grid.size / 2
    else:
        corner[:2] = (workspace.size - grid.size) / 2
    if workspace.size >= grid.size:
        corner[:2] = np.clip(corner[:2], 0.0, workspace.size - grid.size)
    else:
        corner[:2] = (workspace.size - grid.size) / 2
    corner[2] = workspace.table_z - grid.table_z
    T = np.eye(4)
    T[:3, 3] = corner
    return T


def grid_observation(obs: Observation, T_task_grid: np.ndarray, grid: PlanningGrid) -> Observation:
    """`obs` re-expressed in the grid's frame: the grid as the workspace, the camera pose and every cloud moved
    into it, the object pixels those inside the grid. The scene cloud stays whole (collision checks)."""
    T_grid_task = invert(T_task_grid)
    offset = T_task_grid[:3, 3]
    ws = Workspace(
        T_base_task=obs.workspace.T_base_task @ T_task_grid,
        size=grid.size,
        table_z=grid.table_z,
        resolution=grid.resolution,
    )
    pts = obs.points_task - offset
    objects = obs.object_mask & object_pixels(pts, ws)
    return replace(
        obs,
        T_task_cam=T_grid_task @ obs.T_task_cam,
        workspace=ws,
        points_task=pts,
        object_mask=objects,
        target_mask=obs.target_mask & objects,
        scene_cloud=obs.scene_cloud - offset,
        target_cloud=obs.target_cloud - offset,
    )


def grasps_to_task(grasps: list[Grasp], T_task_grid: np.ndarray) -> list[Grasp]:
    """Grid-frame grasps as task-frame ones (pose moved; width, score and info kept)."""
    return [Grasp(T_task_grid @ g.T_task_grasp, g.width, g.score, dict(g.info)) for g in grasps]
