"""A depth camera's errors in the sim, and what the perception does about them: fused frames, isolated
points dropped."""

import numpy as np

from targo.drivers.base import Intrinsics, RGBDFrame
from targo.drivers.sim.camera import DepthNoise, add_depth_noise, depth_edges
from targo.models.perception.clouds import drop_isolated, fuse_frames

INTR = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)


def _step_scene():
    """A box 0.2 m in front of a wall at 1 m, and a strip with no reading."""
    d = np.full((48, 64), 1.0, np.float32)
    d[10:30, 10:30] = 0.8
    d[40:, :] = 0.0
    return d


def test_a_plain_sigma_draws_what_it_always_drew():
    d = _step_scene()
    a = add_depth_noise(d, 0.002, np.random.default_rng(4))
    old = d + np.random.default_rng(4).normal(0.0, 0.002, d.shape).astype(np.float32)
    old[d <= 0] = 0.0
    assert np.array_equal(a, old) and np.array_equal(add_depth_noise(d, DepthNoise(), np.random.default_rng(4)), old)


def test_sigma_grows_with_depth():
    near, far = np.full((200, 200), 0.5, np.float32), np.full((200, 200), 1.5, np.float32)
    n = DepthNoise(sigma=0.001, sigma_per_m2=0.004)
    s_near = np.std(add_depth_noise(near, n, np.random.default_rng(0)) - near)
    s_far = np.std(add_depth_noise(far, n, np.random.default_rng(0)) - far)
    assert abs(s_near - (0.001 + 0.004 * 0.25)) < 2e-4 and abs(s_far - (0.001 + 0.004 * 2.25)) < 5e-4


def test_flying_pixels_and_holes_fall_on_depth_edges_only():
    d = _step_scene()
    edges = depth_edges(d, 0.01)
    assert edges[10, 15] and edges[29, 15] and edges[39, 5] and not edges[20, 20] and not edges[5, 50]
    noisy = add_depth_noise(d, DepthNoise(sigma=0.0, flying=0.5, holes=0.3), np.random.default_rng(1))
    changed = noisy != d
    assert changed.any() and not (changed & ~edges).any()  # nothing moves away from an edge
    flying = changed & (noisy > 0)
    holes = (noisy == 0) & (d > 0)
    assert 0.35 < flying.sum() / edges.sum() < 0.65 and 0.15 < holes.sum() / edges.sum() < 0.45
    lo, hi = 0.8 - 1e-6, 1.0 + 1e-6  # a flying pixel reads between the near and the far surface
    assert np.all((noisy[flying] >= lo) & (noisy[flying] <= hi))


def test_fused_frames_are_quieter_and_outvote_a_flying_pixel():
    d = np.full((48, 64), 0.7, np.float32)
    rng = np.random.default_rng(2)
    frames = [
        RGBDFrame(np.zeros((48, 64, 3), np.uint8), add_depth_noise(d, 0.005, rng), INTR, float(k)) for k in range(9)
    ]
    frames[0].depth[5, 5] = 0.3  # one frame's flying pixel
    for f in frames[:5]:
        f.depth[7, 7] = 0.0  # most frames read nothing here
    fused = fuse_frames(frames)
    ok = np.ones(d.shape, bool)
    ok[5, 5] = ok[7, 7] = False
    # the median of 9 frames: about 1.25 / sqrt(9) of one frame's noise
    assert np.std((fused.depth - d)[ok]) < 0.5 * np.std((frames[1].depth - d)[ok])
    assert abs(fused.depth[5, 5] - 0.7) < 0.02 and fused.depth[7, 7] == 0.0
    assert fused.timestamp == 8.0 and fuse_frames(frames[:1]) is frames[0]


def test_isolated_points_are_dropped_and_surfaces_kept():
    g = np.stack(np.meshgrid(np.arange(0, 0.1, 0.003), np.arange(0, 0.1, 0.003)), -1).reshape(-1, 2)
    plane = np.c_[g, np.full(len(g), 0.1)]
    flying = np.array([[0.05, 0.05, 0.2], [0.3, 0.3, 0.3], [0.05, 0.06, 0.25]])
    kept = drop_isolated(np.concatenate([plane, flying]))
    assert len(kept) == len(plane) and np.allclose(kept, plane)
