"""The learned planners' grid around the target (targo.models.planning.grid)."""

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from targo.core.gripper import PANDA_HAND
from targo.core.workspace import Workspace
from targo.models.planning.grid import PlanningGrid, TargetTooLarge, grid_observation, place_grid
from targo.models.planning.interface import Plan, Planner
from targo.models.planning.learned import _Run

GRID = PlanningGrid()


def test_the_sim_cell_is_its_own_grid():
    ws = Workspace()
    target = np.array([[0.02, 0.03, 0.06], [0.05, 0.29, 0.1]])
    assert np.array_equal(place_grid(target, ws, GRID), np.eye(4))


@settings(max_examples=200, deadline=None)
@given(
    size=st.floats(0.3, 1.0),
    table_z=st.floats(0.0, 0.2),
    centre=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    half=st.tuples(st.floats(0.005, 0.149), st.floats(0.005, 0.149)),
)
def test_the_grid_holds_the_target_and_stays_in_the_cell(size, table_z, centre, half):
    ws = Workspace(size=size, table_z=table_z)
    c = np.minimum(np.array(centre) * size, size)
    lo, hi = np.maximum(c - half, 0), np.minimum(c + half, size)
    target = np.array([[lo[0], lo[1], table_z + 0.01], [hi[0], hi[1], table_z + 0.05]])
    T = place_grid(target, ws, GRID)
    corner = T[:3, 3]
    assert np.array_equal(T[:3, :3], np.eye(3))
    assert np.all(corner[:2] >= -1e-12) and np.all(corner[:2] + GRID.size <= size + 1e-9)
    assert corner[2] == pytest.approx(table_z - GRID.table_z)  # the network's table on the cell's
    # the whole target is in the grid (it is at most 0.3 m wide), centred on it where the cell leaves room
    assert np.all(lo >= corner[:2] - 1e-9) and np.all(hi <= corner[:2] + GRID.size + 1e-9)
    free = (c - GRID.size / 2 >= 0) & (c + GRID.size / 2 <= size)
    mid = (lo + hi) / 2
    assert np.allclose((corner[:2] + GRID.size / 2)[free], mid[free])


def test_a_target_wider_than_the_grid_is_refused_in_one_line():
    ws = Workspace(size=0.7)
    target = np.array([[0.1, 0.1, 0.06], [0.44, 0.2, 0.1]])
    with pytest.raises(TargetTooLarge, match=r"^the target spans 0\.34 m, more than the planner's 0\.30 m grid$"):
        place_grid(target, ws, GRID)


def test_the_grid_observation_moves_every_cloud_and_keeps_the_whole_scene():
    from targo.models.perception.clouds import Observation

    ws = Workspace(size=0.7)
    pts = np.full((2, 3, 3), np.nan)
    pts[0, 0] = [0.05, 0.05, 0.1]  # an object far from the target: outside the grid
    pts[1, 1] = [0.5, 0.5, 0.1]  # the target
    pts[1, 2] = [0.55, 0.45, 0.1]  # a neighbour inside the grid
    objects = np.isfinite(pts).all(axis=-1)
    tmask = np.zeros_like(objects)
    tmask[1, 1] = True
    obs = Observation(None, np.eye(4), ws, pts, objects, tmask, pts[objects], pts[tmask], PANDA_HAND)
    T = place_grid(obs.target_cloud, ws, GRID)
    sub = grid_observation(obs, T, GRID)
    assert np.allclose(T[:3, 3], [0.35, 0.35, 0.0])
    assert sub.workspace.size == 0.3 and np.allclose(sub.workspace.T_base_task, ws.T_base_task @ T)
    assert sub.object_mask.sum() == 2 and not sub.object_mask[0, 0]  # the far object is not the network's
    assert len(sub.scene_cloud) == 3  # ... but it is still in the collision check
    assert np.allclose(sub.target_cloud, [[0.15, 0.15, 0.1]]) and np.allclose(sub.T_task_cam[:3, 3], -T[:3, 3])


def test_the_checkpoint_says_its_grid():
    assert PlanningGrid.from_meta({}) == GRID
    assert PlanningGrid.from_meta({"grid": {"size": 0.5, "table_z": 0.02}}) == PlanningGrid(0.5, 0.02, 40)
    assert PlanningGrid.from_meta({"grid": {"size": "x"}}) == GRID
    assert PlanningGrid.from_meta({"grid": {"size": 50.0, "table_z": 0.05}}) == GRID  # out of range


def test_a_too_large_target_is_a_recorded_no_grasp(caplog):
    from targo.models.networks import checkpoints as ck
    from targo.models.perception.clouds import Observation
    from targo.models.planning.learned import GigaPlanner

    ws = Workspace(size=0.7)
    pts = np.zeros((1, 2, 3))
    pts[0, 0], pts[0, 1] = [0.1, 0.1, 0.1], [0.5, 0.1, 0.1]
    mask = np.ones((1, 2), bool)
    obs = Observation(None, np.eye(4), ws, pts, mask, mask, pts[0], pts[0], PANDA_HAND)
    with caplog.at_level(logging.WARNING, logger="targo.models.planning.learned"):
        plan = GigaPlanner(ck.build("giga").eval(), {}).plan(obs)
    assert plan.grasps == [] and plan.rejections == {"the target spans 0.40 m, more than the planner's 0.30 m grid": 1}
    assert "the target spans 0.40 m" in caplog.text


class _BothPaths(Planner):
    """Plans through the grid and straight on the cell's own grid (the path before the grid existed)."""

    def __init__(self, inner):
        self.inner, self.pairs = inner, []

    def plan(self, obs) -> Plan:
        direct = [(g.T_task_grasp.copy(), g.width, g.score) for g in self.inner._grasps(obs, _Run())]
        plan = self.inner.plan(obs)
        self.pairs.append((direct, [(g.T_task_grasp, g.width, g.score) for g in plan.grasps]))
        return plan


@pytest.mark.parametrize("name", [pytest.param("targo-net", marks=pytest.mark.slow), "giga", "vgn"])
def test_plans_in_the_0_3_m_cell_are_unchanged_by_the_grid(name):
    """On the 0.3 m benchmark's scenes (seed 12345) the grid is the cell's: every grasp of every target is
    the one the planner made on the cell's grid, bit for bit."""
    from targo.models.planning.registry import make_planner
    from targo.protocols.offline_benchmark import benchmark_scene

    both = _BothPaths(make_planner(name))
    benchmark_scene({name: both}, 0, 12345)
    assert len(both.pairs) >= 3
    for direct, gridded in both.pairs:
        assert len(direct) == len(gridded)
        for (T0, w0, s0), (T1, w1, s1) in zip(direct, gridded):
            assert np.array_equal(T0, T1) and w0 == w1 and s0 == s1
