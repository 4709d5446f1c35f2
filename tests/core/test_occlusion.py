"""Occlusion level: the formula on counts and masks, and the simulator's exact value on hand-built scenes
checked against an independent ray-casting computation."""

import numpy as np
import pytest

from targo.core.geometry import transform_points
from targo.core.levels import bin_of, level_of, level_range, occlusion_level
from targo.drivers.sim.objects import ObjectSpec
from targo.drivers.sim.truth import sim_occlusion_levels
from targo.models.perception.clouds import backproject
from targo.models.perception.occlusion import occlusion_from_segmentation


def test_formula_on_counts():
    assert occlusion_level(100, 100) == 0.0
    assert occlusion_level(25, 100) == pytest.approx(0.75)
    assert occlusion_level(0, 80) == 1.0
    with pytest.raises(ValueError):
        occlusion_level(0, 0)


def test_formula_on_masks():
    scene = np.full((10, 10), -1)
    alone = np.full((10, 10), -1)
    alone[2:6, 2:7] = 5  # 20 pixels alone
    scene[2:6, 2:7] = 5
    scene[2:6, 2:4] = 9  # an occluder hides 8 of them
    assert occlusion_from_segmentation(scene, alone, 5) == pytest.approx(8 / 20)


def test_levels_and_bins():
    assert level_range("HARD") == (0.6, 0.9)
    assert level_of(0.29999) == "easy" and level_of(0.3) == "medium" and level_of(0.9) is None
    assert bin_of(0.0) == "[0.0, 0.1)" and bin_of(0.85) == "[0.8, 0.9)" and bin_of(0.95) is None
    from targo.core.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="easy, hard, medium"):
        level_range("extreme")


def _ray_hits_box(origin, targets, centre, half):
    """Slab test: does the segment origin -> target cross the axis-aligned box? (vectorised)"""
    d = targets - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (centre - half - origin) / d
        t2 = (centre + half - origin) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return (tmax >= np.maximum(tmin, 0)) & (tmin < 1 - 1e-6)


@pytest.mark.parametrize("shift", [0.0, 0.02, 0.035, 0.08])
def test_sim_occlusion_matches_ray_casting(sim_cell, shift):
    """A box target with a wall-like occluder between it and the camera, slid sideways by `shift`.

    Expected OL: the fraction of the target-alone pixels whose ray from the camera meets the occluder.
    """
    world = sim_cell.sim
    world.reset(seed=0)
    ws = world.workspace
    base = lambda x, y, z: transform_points(ws.T_base_task, [[x, y, z]])[0]  # noqa: E731
    target = world.spawn(ObjectSpec("t", "box", (0.05, 0.05, 0.08)), base(0.15, 0.18, ws.table_z + 0.04))
    occ_half = np.array([0.03, 0.005, 0.05])
    occ_centre = base(0.15 - 0.03 + shift, 0.10, ws.table_z + 0.05)
    occluder = world.spawn(ObjectSpec("o", "box", tuple(2 * occ_half), mass=0.0), occ_centre)
    world.p.changeDynamics(occluder, -1, mass=0)  # keep it exactly where it was put
    ol = sim_occlusion_levels(world, [target])[target]

    # independent expectation: back-project the target-alone depth and cast rays to the occluder
    alone_seg = world.render_alone(target)
    state = world.p.saveState()
    world.p.resetBasePositionAndOrientation(occluder, [5, 5, -5], [0, 0, 0, 1])
    _, depth, _ = world.render()
    world.p.restoreState(state)
    pts_cam = backproject(depth, world.intrinsics)[alone_seg == target]
    pts_base = transform_points(world.T_base_cam, pts_cam)
    hidden = _ray_hits_box(world.T_base_cam[:3, 3], pts_base, occ_centre, occ_half)
    expected = hidden.mean()
    assert ol == pytest.approx(expected, abs=0.02)
    world.reset(seed=0)


def test_target_alone_is_unoccluded_and_full_wall_hides_it(sim_cell):
    world = sim_cell.sim
    world.reset(seed=0)
    ws = world.workspace
    base = lambda x, y, z: transform_points(ws.T_base_task, [[x, y, z]])[0]  # noqa: E731
    t = world.spawn(ObjectSpec("t", "cylinder", (0.03, 0.08)), base(0.15, 0.18, ws.table_z + 0.04))
    assert sim_occlusion_levels(world)[t] == 0.0
    wall = world.spawn(ObjectSpec("w", "box", (0.25, 0.01, 0.25), mass=0.0), base(0.15, 0.09, ws.table_z + 0.125))
    assert sim_occlusion_levels(world, [t])[t] == pytest.approx(1.0, abs=1e-9)
    world.remove(wall)
    assert sim_occlusion_levels(world, [t])[t] == 0.0
    world.reset(seed=0)


@pytest.mark.parametrize("wall_height", [0.0, 0.05, 0.09, 0.12])
def test_estimate_matches_the_exact_level_for_a_wall_in_front(sim_cell, wall_height):
    """The estimate (visible cloud extruded to the table, hull projected) against the simulator's exact OL,
    with a wall in front of a box hiding its lower part; the depth is the camera's, noise included."""
    from targo.models.perception.occlusion import estimate_occlusion

    world = sim_cell.sim
    world.reset(seed=0)
    ws = world.workspace
    base = lambda x, y, z: transform_points(ws.T_base_task, [[x, y, z]])[0]  # noqa: E731
    target = world.spawn(ObjectSpec("t", "box", (0.06, 0.05, 0.14)), base(0.15, 0.18, ws.table_z + 0.07))
    if wall_height:
        wall = world.spawn(
            ObjectSpec("w", "box", (0.16, 0.01, wall_height), mass=0.0), base(0.15, 0.10, ws.table_z + wall_height / 2)
        )
        world.p.changeDynamics(wall, -1, mass=0)
    exact = sim_occlusion_levels(world, [target])[target]
    frame = sim_cell.camera.capture()
    est = estimate_occlusion(frame.depth, frame.intrinsics, sim_cell.T_task_cam, frame.truth.segmentation == target, ws)
    assert est.visible == int((frame.truth.segmentation == target).sum())
    assert est.level == pytest.approx(exact, abs=0.05)
    if wall_height >= 0.09:
        assert est.level > 0.3
    world.reset(seed=0)


def test_estimate_refuses_a_mask_with_too_few_points(sim_cell):
    from targo.models.perception.occlusion import estimate_occlusion
    from targo.models.perception.segmentation import SegmentationError

    frame = sim_cell.camera.capture()
    mask = np.zeros(frame.depth.shape, bool)
    mask[400:404, 300:305] = True  # 20 pixels on the table
    with pytest.raises(SegmentationError, match="20 pixels with depth; at least 25"):
        estimate_occlusion(frame.depth, frame.intrinsics, sim_cell.T_task_cam, mask, sim_cell.workspace)
    holes = frame.depth.copy()
    mask[400:410, 300:310] = True
    holes[400:410, 300:308] = np.nan  # depth holes do not count as points
    with pytest.raises(SegmentationError, match="20 pixels with depth"):
        estimate_occlusion(holes, frame.intrinsics, sim_cell.T_task_cam, mask, sim_cell.workspace)
