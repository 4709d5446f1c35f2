"""The planner interface: what the trial runner and the benchmark ask of a planner, and what one plan gives
back. Every planner (antipodal, GIGA, VGN, TARGO-Net, the edge networks, a plugin) implements it, and a
plan returns everything a caller reads: a planner keeps nothing between plans, so a plugin that implements
only this gets the same row, review and recording as a built-in one."""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from targo.models.planning.grasp import Grasp


@dataclass
class Plan:
    """One plan: ranked task-frame grasps (best first, each past the hand collision check; empty if none),
    why candidates were dropped (reason -> count), seconds per stage, the completed target (task frame,
    metres) where the planner completes one (TARGO-Net), else None, and the cube a learned planner's grid
    covered (its corner `T_task_grid` and side `grid_size`), else None. `queries`: the grid points (or
    edges) the network scored; `occupancy`: where the planner completes the scene (GIGA), what decodes its
    occupancy logits on the grid's 40^3 voxels (voxel i at i * voxel), on demand, since only the benchmark's
    completion metrics need them."""

    grasps: list[Grasp]
    rejections: dict[str, int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    completed: np.ndarray | None = None
    T_task_grid: np.ndarray | None = None
    grid_size: float | None = None
    queries: int = 0
    occupancy: Callable[[], np.ndarray] | None = None


def describe_weights(provenance: dict, digits: int = 12) -> str:
    """A planner's weights as people read them: "path, weights sha256 0b35694a..." ("" without weights)."""
    if not provenance:
        return ""
    return f"{provenance.get('path', '?')}, weights sha256 {str(provenance.get('weights_sha256', '?'))[:digits]}"


class Planner(abc.ABC):
    """A grasp planner on the trial's Observation."""

    name: str = "planner"

    @abc.abstractmethod
    def plan(self, obs) -> Plan:
        """Plan grasps on the target of `obs` (a `targo.models.perception.clouds.Observation`)."""

    def provenance(self) -> dict:
        """{"path", "weights_sha256", "file_sha256"} of the weights behind the grasps (the tensors' hash and
        the file's); {} for a planner without weights."""
        return {}

    def trained_hand(self) -> str | None:
        """The gripper model (targo.core.gripper.GRIPPER_MODELS) the planner's weights were trained for, or
        None for a planner that plans for whatever hand the Observation carries."""
        return None
