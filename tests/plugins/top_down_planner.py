"""A worked example of a planner plugin: a lab's own planner, here the antipodal planner restricted to grasps
that approach from within `max_tilt_deg` of straight down (a cell whose camera or fixture leaves no room for
tilted approaches). A plugin is any factory that takes the `--checkpoint` path (or None) and returns a
`targo.models.planning.interface.Planner`; this one reads its settings from that file (JSON).

Registered by a package's metadata:

    [project.entry-points."targo.planners"]
    top-down = "top_down_planner:make"
"""

import json
from pathlib import Path

import numpy as np

from targo.models.planning.antipodal import AntipodalPlanner
from targo.models.planning.interface import Plan, Planner


class TopDownPlanner(Planner):
    name = "top-down"

    def __init__(self, max_tilt_deg: float = 20.0, settings: Path | None = None):
        self.inner = AntipodalPlanner()
        self.max_tilt_deg = max_tilt_deg
        self.settings = settings

    def plan(self, obs) -> Plan:
        plan = self.inner.plan(obs)
        down = np.array([0.0, 0.0, -1.0])  # the approach (grasp frame +z) of a grasp from straight above
        cos = np.cos(np.radians(self.max_tilt_deg))
        keep = [g for g in plan.grasps if float(g.T_task_grasp[:3, 2] @ down) >= cos]
        rejections = dict(plan.rejections)
        if len(keep) < len(plan.grasps):
            rejections["tilted"] = len(plan.grasps) - len(keep)
        return Plan(keep, rejections, plan.timings)


def make(checkpoint: Path | None) -> Planner:
    settings = json.loads(checkpoint.read_text()) if checkpoint is not None else {}
    return TopDownPlanner(float(settings.get("max_tilt_deg", 20.0)), checkpoint)


def broken(checkpoint: Path | None) -> Planner:
    raise RuntimeError("the weights do not fit this network")


def not_a_planner(checkpoint: Path | None):
    return np.zeros(3)
