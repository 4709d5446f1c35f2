"""Clouds from the view (targo.models.perception.clouds): the packed voxel keys give the plain unique of voxel
rows, and one view back-projected for every target (with its scene's TSDF inputs computed once) gives each
target's own."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import clouds

from targo.core.geometry import invert
from targo.drivers.sim.objects import TEST_OBJECTS
from targo.models.perception.clouds import observe, voxel_downsample, with_target
from targo.models.perception.tsdf import model_inputs, scene_inputs


def _voxel_downsample_plain(points: np.ndarray, voxel: float) -> np.ndarray:
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), points)
    return sums / counts[:, None]


@settings(max_examples=60, deadline=None)
@given(clouds, st.sampled_from([0.003, 0.004, 0.005, 0.01]))
def test_voxel_downsample_is_the_plain_unique_of_voxel_rows(points, voxel):
    assert np.array_equal(voxel_downsample(points, voxel), _voxel_downsample_plain(points, voxel))


def test_voxel_downsample_of_a_cloud_too_wide_for_one_integer_per_voxel():
    points = np.array([[0.0, 0.0, 0.0], [1e15, 0.0, 0.0], [0.001, 0.001, 0.001]])
    assert np.array_equal(voxel_downsample(points, 0.004), _voxel_downsample_plain(points, 0.004))


def test_one_view_back_projected_for_every_target_and_its_scene_inputs_once(sim_cell):
    world = sim_cell.sim
    world.reset(seed=3)
    uids = world.place_packed(list(TEST_OBJECTS[:4]), np.random.default_rng(3))
    frame = sim_cell.camera.capture()
    seg, ws = frame.truth.segmentation, sim_cell.workspace
    view = observe(frame, sim_cell.T_task_cam, ws, hand=sim_cell.gripper.geometry)
    T_cam_task, scene_mask = invert(sim_cell.T_task_cam), np.isin(seg, uids)
    shared = scene_inputs(frame.depth, frame.intrinsics, T_cam_task, ws.size, scene_mask, ws.table_z)
    seen = [u for u in uids if (seg == u).sum() > 50]
    assert len(seen) >= 2
    for uid in seen:
        plain = observe(frame, sim_cell.T_task_cam, ws, seg == uid, hand=sim_cell.gripper.geometry)
        fast = with_target(view, seg == uid)
        assert np.array_equal(fast.target_mask, plain.target_mask)
        assert np.array_equal(fast.target_cloud, plain.target_cloud)
        assert np.array_equal(fast.scene_cloud, plain.scene_cloud)
        args = (frame.depth, frame.intrinsics, T_cam_task, ws.size, seg == uid, scene_mask, ws.table_z)
        once, each = model_inputs(*args, scene=shared), model_inputs(*args)
        assert list(once) == list(each)
        assert all(np.array_equal(once[k], each[k]) for k in each)
