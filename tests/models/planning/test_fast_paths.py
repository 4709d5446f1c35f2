"""The labeller's and the planners' fast paths give the plain computations' answers, bit for bit: the packed
voxel keys, the columns filled at once, the slab before the point-in-box test, the two percentiles by one
sort, one view back-projected for every target, the scene's TSDF inputs computed once per view."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from targo.core.geometry import invert, pose
from targo.core.gripper import PANDA_HAND
from targo.drivers.sim.objects import TEST_OBJECTS
from targo.models.perception.clouds import observe, voxel_downsample, with_target
from targo.models.perception.tsdf import model_inputs, scene_inputs
from targo.models.planning.antipodal import extrude_to_table, percentiles_1_99
from targo.models.planning.grasp import gripper_boxes, points_in_boxes, points_near_boxes

clouds = st.integers(1, 3000).flatmap(
    lambda n: st.integers(0, 2**32 - 1).map(lambda s: np.random.default_rng(s).uniform(-0.05, 0.35, (n, 3)))
)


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


@settings(max_examples=40, deadline=None)
@given(clouds, st.sampled_from([0.0, 0.05, -0.003]))
def test_the_columns_filled_at_once_are_np_arange_per_column(points, table_z):
    step = 0.005
    plain = [points]
    for p in voxel_downsample(points, step):
        zs = np.arange(p[2] - step, table_z + step / 2, -step)
        plain.append(np.column_stack([np.full(len(zs), p[0]), np.full(len(zs), p[1]), zs]))
    assert np.array_equal(extrude_to_table(points, table_z, step), np.concatenate(plain))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 400), st.integers(0, 2**32 - 1), st.booleans())
def test_both_percentiles_by_one_sort_are_np_percentile(n, seed, rounded):
    x = np.random.default_rng(seed).normal(0.1, 0.02, n)
    x = np.round(x, 3) if rounded else x  # ties
    assert percentiles_1_99(x) == tuple(np.percentile(x, (1, 99)))


@settings(max_examples=60, deadline=None)
@given(clouds, st.integers(0, 2**32 - 1))
def test_the_slab_before_the_box_test_keeps_every_point_in_the_boxes(points, seed):
    rng = np.random.default_rng(seed)
    T = pose(Rotation.random(random_state=seed).as_matrix(), rng.uniform(0.0, 0.3, 3))
    boxes = gripper_boxes(PANDA_HAND, 0.05)
    for margin in (0.004, 0.0, -0.0015):
        inside = points_in_boxes((points - T[:3, 3]) @ T[:3, :3], boxes, margin)
        near = points_near_boxes(points, T, boxes, margin)
        near_inside = points_in_boxes((near - T[:3, 3]) @ T[:3, :3], boxes, margin)
        assert near_inside.sum() == inside.sum()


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
