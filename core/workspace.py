"""The cell's geometry: the workspace (task frame) and the container. The Cell itself, with its drivers, is
`targo.drivers.cell`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from targo.core.geometry import pose, transform_points


@dataclass(frozen=True)
class Workspace:
    """A cube of `size` metres with the task frame at one corner, z up, the table at z = table_z (task frame).

    The models use a 40^3 grid over it whatever its size (0.3 m in the sim, 0.7 m in the paper's real cell).
    """

    T_base_task: np.ndarray = field(default_factory=lambda: pose(translation=(0.30, -0.15, -0.05)))
    size: float = 0.30
    table_z: float = 0.05
    resolution: int = 40

    @property
    def voxel_size(self) -> float:
        return self.size / self.resolution

    def contains(self, points_task: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Mask of task-frame points inside the cube (shrunk by `margin`)."""
        p = np.asarray(points_task)
        return np.all((p >= margin) & (p <= self.size - margin), axis=1)

    def corners_base(self) -> np.ndarray:
        s = self.size
        c = np.array([[x, y, z] for x in (0, s) for y in (0, s) for z in (0, s)], float)
        return transform_points(self.T_base_task, c)

    def resized(self, size: float) -> Workspace:
        """The same cube's centre (in x and y) and table, `size` metres a side: the sim's 0.3 m cell grown to
        the paper's 0.7 m one for the offline benchmark."""
        corner = self.T_base_task[:3, 3] + [(self.size - size) / 2, (self.size - size) / 2, 0.0]
        T = self.T_base_task.copy()
        T[:3, 3] = corner
        return Workspace(T_base_task=T, size=size, table_z=self.table_z, resolution=self.resolution)


@dataclass(frozen=True)
class Container:
    """Where a grasped target is placed: an open box, centre of its floor and inner half-extents, base frame."""

    center: tuple = (0.45, 0.33, 0.0)
    half_extents: tuple = (0.10, 0.10, 0.06)

    @classmethod
    def beside(cls, workspace: Workspace, half_extents: tuple = (0.10, 0.10, 0.06)) -> Container:
        """The sim's place for it: on the table beside the workspace's +y edge (8 cm clear of it), level with
        the workspace's centre in x; for the 0.3 m sim cell, the default container."""
        c = workspace.T_base_task @ [workspace.size / 2, workspace.size, 0.0, 1.0]
        table = workspace.T_base_task @ [0.0, 0.0, workspace.table_z, 1.0]
        return cls(
            (round(float(c[0]), 9), round(float(c[1] + 0.08 + half_extents[1]), 9), round(float(table[2]), 9)),
            half_extents,
        )

    def contains(self, p_base: np.ndarray) -> bool:
        c, h = np.asarray(self.center), np.asarray(self.half_extents)
        d = np.asarray(p_base) - c
        return bool(abs(d[0]) <= h[0] and abs(d[1]) <= h[1] and -0.01 <= d[2] <= 2 * h[2] + 0.05)
