"""The hand's collision test (targo.models.planning.grasp): the slab before the point-in-box test keeps every point
in the boxes."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import clouds
from scipy.spatial.transform import Rotation

from targo.core.geometry import pose
from targo.core.gripper import PANDA_HAND
from targo.models.planning.grasp import gripper_boxes, points_in_boxes, points_near_boxes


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
