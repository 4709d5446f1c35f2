"""The planner interface: what the trial runner and the benchmark ask of a planner, and what one plan gives
back. Every planner (antipodal, GIGA, VGN, TARGO-Net) implements it, so callers read a plan's fields
instead of probing the planner for optional attributes."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from targo.models.planning.grasp import Grasp


@dataclass
class Plan:
    """One plan: ranked task-frame grasps (best first, each past the hand collision check; empty if none),
    why candidates were dropped (reason -> count), seconds per stage, the completed target (task frame,
    metres) where the planner completes one (TARGO-Net), else None, and the cube a learned planner's grid
    covered (its corner `T_task_grid` and side `grid_size`), else None."""

    grasps: list[Grasp]
    rejections: dict[str, int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    completed: np.ndarray | None = None
    T_task_grid: np.ndarray | None = None
    grid_size: float | None = None


class Planner(abc.ABC):
    """A grasp planner on the trial's Observation."""

    name: str = "planner"

    @abc.abstractmethod
    def plan(self, obs) -> Plan:
        """Plan grasps on the target of `obs` (a `targo.models.perception.clouds.Observation`)."""

    def provenance(self) -> dict:
        """{"path", "sha256"} of the weights behind the grasps; {} for a planner without weights."""
        return {}

    def trained_hand(self) -> str | None:
        """The gripper model (targo.core.gripper.GRIPPER_MODELS) the planner's weights were trained for, or
        None for a planner that plans for whatever hand the Observation carries."""
        return None

    def occupancy_volume(self) -> np.ndarray | None:
        """The scene completion of the last plan (occupancy logits on the 40^3 grid) where the planner has
        one (GIGA), else None."""
        return None
