"""The simulated camera's optics: TARGO's intrinsics and side view, OpenCV-to-OpenGL matrices for PyBullet's
renderer, the depth buffer's conversion to metres and the depth noise."""

from __future__ import annotations

import math

import numpy as np

from targo.core.geometry import invert, spherical_camera
from targo.drivers.base import Intrinsics

NEAR, FAR = 0.1, 2.0
TARGO_INTRINSICS = Intrinsics(640, 480, 540.0, 540.0, 320.0, 240.0)


def side_view_T_task_cam(size: float = 0.3) -> np.ndarray:
    """T_task_cam of TARGO's side view: r = 0.6, 60 deg from vertical, from -y, at the workspace centre, z 0.1.

    Scaled with the workspace so a larger cell keeps the same view of it.
    """
    k = size / 0.3
    return spherical_camera((size / 2, size / 2, 0.10 * k), 0.6 * k, math.pi / 3, -math.pi / 2)


def opengl_matrices(T_world_cam: np.ndarray, intr: Intrinsics, supersample: int = 1):
    """PyBullet view and projection matrices (column-major lists) for an OpenCV camera with intrinsics K.

    The tiny renderer draws one pixel high with the textbook projection; cy + 1 puts pixels where
    K says (sim_calibration_notes.md).
    """
    s = supersample
    W, H = intr.width * s, intr.height * s
    fx, fy = intr.fx * s, intr.fy * s
    cx = intr.cx * s + (s - 1) / 2
    cy = intr.cy * s + (s - 1) / 2 + 1.0
    view = np.diag([1.0, 1.0, -1.0, 1.0]) @ invert(T_world_cam)
    persp = np.array([[fx, 0, -cx, 0], [0, fy, -cy, 0], [0, 0, NEAR + FAR, NEAR * FAR], [0, 0, -1, 0]])
    ortho = np.array(
        [
            [2.0 / W, 0, 0, -1.0],
            [0, -2.0 / H, 0, 1.0],
            [0, 0, -2.0 / (FAR - NEAR), -(FAR + NEAR) / (FAR - NEAR)],
            [0, 0, 0, 1],
        ]
    )
    return view.flatten(order="F").tolist(), (ortho @ persp).flatten(order="F").tolist(), (W, H)


def zbuffer_to_depth(zbuf: np.ndarray) -> np.ndarray:
    """PyBullet's normalised depth buffer -> metres along the optical axis (0 where nothing is within FAR)."""
    depth = (FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)).astype(np.float32)
    depth[zbuf >= 1.0 - 1e-6] = 0.0
    return depth


def add_depth_noise(depth: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Additive Gaussian depth noise (TARGO's default sigma 0.002 m) on valid pixels."""
    if sigma <= 0:
        return depth.copy()
    noisy = depth + rng.normal(0.0, sigma, depth.shape).astype(np.float32)
    noisy[depth <= 0] = 0.0
    return noisy
