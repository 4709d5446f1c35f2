"""TSDF sign, truncation and grid-index conventions on a known primitive (a plane seen from straight above),
for the sim's 0.3 m workspace and the paper's 0.7 m one, and the model inputs of a simulated scene."""

import numpy as np
import pytest

from targo.core.geometry import invert, look_at
from targo.drivers.base import Intrinsics
from targo.models.perception.tsdf import denormalize, model_inputs, normalize, resample, surface_points, tsdf_grid

INTR = Intrinsics(640, 480, 540.0, 540.0, 320.0, 240.0)


@pytest.mark.parametrize("size", [0.3, 0.7])
def test_plane_seen_from_above(size):
    h = size / 3 + 0.00123  # the plane's height, off the voxel lattice
    T_task_cam = look_at([size / 2, size / 2, 1.0], [size / 2, size / 2, 0.0], up=(0, 1, 0))
    depth = np.full((480, 640), 1.0 - h, np.float32)
    depth[:5, :5] = np.nan  # holes are skipped, not read as 0 m
    grid = tsdf_grid(depth, INTR, invert(T_task_cam), size)
    voxel, trunc = size / 40, 4 * size / 40
    assert grid.shape == (40, 40, 40) and grid.dtype == np.float32
    col = grid[20, 20]
    for k in range(40):
        z = (k + 0.5) * voxel  # voxel k covers [k, k+1) * voxel: its centre
        tsdf = (z - h) / trunc  # positive on the camera's side
        if abs(tsdf) < 0.97:
            assert col[k] == pytest.approx((tsdf + 1) / 2, abs=1e-3), k
        elif abs(tsdf) > 1.0:
            assert col[k] == 0.0, k  # beyond the truncation: unseen or far (0)
    assert (grid[5:35, 5:35, :][grid[5:35, 5:35, :] > 0] > 0).all()
    k_surface = int(h // voxel)
    assert grid[20, 20, k_surface + 1] > 0.5 > grid[20, 20, k_surface - 1] > 0
    pts = surface_points(depth, INTR, invert(T_task_cam), size)
    assert np.allclose(pts[:, 2], h, atol=1e-4) and len(pts) > 30 * 30


def test_normalisation_and_resampling():
    p = np.array([[0.0, 0.35, 0.7]])
    assert np.allclose(normalize(p, 0.7), [[-0.5, 0.0, 0.5]]) and np.allclose(denormalize(normalize(p, 0.7), 0.7), p)
    few = np.random.default_rng(0).random((10, 3))
    r = resample(few, 2048)
    assert r.shape == (2048, 3) and np.array_equal(r[:10], few) and np.all(r[10:] == few[-1])
    many = np.random.default_rng(1).random((5000, 3))
    r = resample(many, 2048)
    assert r.shape == (2048, 3) and len(np.unique(r, axis=0)) == 2048
    assert resample(np.zeros((0, 3)), 16).shape == (16, 3)


def test_model_inputs_of_a_sim_scene(sim_cell):
    world = sim_cell.sim
    world.reset(seed=7)
    from targo.drivers.sim.objects import TEST_OBJECTS

    uids = world.place_packed(list(TEST_OBJECTS[:5]), np.random.default_rng(7))
    frame = sim_cell.camera.capture()
    seg = frame.truth.segmentation
    target = max(uids, key=lambda u: int((seg == u).sum()))
    ws = sim_cell.workspace
    out = model_inputs(
        frame.depth,
        frame.intrinsics,
        invert(sim_cell.T_task_cam),
        ws.size,
        seg == target,
        np.isin(seg, uids),
        ws.table_z,
    )
    seen_scene, seen_targ = out["grid_scene"] > 0, out["grid_targ"] > 0
    assert seen_targ.sum() > 20 and seen_scene.sum() > 5 * seen_targ.sum()
    # the target grid holds nothing far from the target
    lo, hi = world.p.getAABB(target)
    from targo.core.geometry import transform_points

    box = transform_points(invert(ws.T_base_task), np.array([lo, hi]))
    idx = np.argwhere(seen_targ) * ws.voxel_size
    pad = 4 * ws.voxel_size + 0.01
    assert np.all((idx >= box.min(axis=0) - pad) & (idx <= box.max(axis=0) + pad))
    for key in ("pc_scene", "pc_targ"):
        assert len(out[key]) > 0 and ws.contains(out[key]).all() and (out[key][:, 2] > ws.table_z).all()
    world.reset(seed=0)
