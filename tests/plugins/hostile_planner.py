"""A hostile planner plugin: the antipodal planner's best grasp, spoiled one way per factory (a width far
beyond any hand's stroke, a negative width, a NaN in the pose, a reflection for a rotation), or a planner that
raises or returns something that is not a Plan. The planner boundary must refuse each."""

from pathlib import Path

import numpy as np

from targo.models.planning.antipodal import AntipodalPlanner
from targo.models.planning.grasp import Grasp
from targo.models.planning.interface import Plan, Planner


class Spoiled(Planner):
    def __init__(self, name: str, spoil):
        self.name, self.spoil, self.inner = name, spoil, AntipodalPlanner()

    def plan(self, obs) -> Plan:
        plan = self.inner.plan(obs)
        if not plan.grasps:
            return plan
        best = plan.grasps[0]
        return Plan([self.spoil(Grasp(best.T_task_grasp.copy(), best.width, best.score))], plan.rejections)


def _width(w):
    def spoil(g):
        g.width = w
        return g

    return spoil


def _nan(g):
    g.T_task_grasp[0, 3] = np.nan
    return g


def _mirror(g):
    g.T_task_grasp[:3, 0] *= -1  # a reflection: orthonormal, determinant -1
    return g


def wide(checkpoint: Path | None) -> Planner:
    return Spoiled("wide", _width(5.0))


def negative(checkpoint: Path | None) -> Planner:
    return Spoiled("negative", _width(-1.0))


def nan_pose(checkpoint: Path | None) -> Planner:
    return Spoiled("nan-pose", _nan)


def mirrored(checkpoint: Path | None) -> Planner:
    return Spoiled("mirrored", _mirror)


class Raising(Planner):
    name = "raising"

    def plan(self, obs) -> Plan:
        raise ZeroDivisionError("the lab's planner divided by zero")


class ReturnsNone(Planner):
    name = "returns-none"

    def plan(self, obs):
        return None


def raising(checkpoint: Path | None) -> Planner:
    return Raising()


def returns_none(checkpoint: Path | None) -> Planner:
    return ReturnsNone()
