"""The antipodal planner's exact fast paths (targo.models.planning.antipodal): the columns under a cloud filled at
once, both percentiles of a finger band from one sort."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import clouds

from targo.models.perception.clouds import voxel_downsample
from targo.models.planning.antipodal import extrude_to_table, percentiles_1_99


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
