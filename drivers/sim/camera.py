"""The simulated camera's optics: TARGO's intrinsics and side view, OpenCV-to-OpenGL matrices for PyBullet's
renderer, the depth buffer's conversion to metres and the depth noise."""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    K says.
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


@dataclass(frozen=True)
class DepthNoise:
    """A depth camera's errors: Gaussian noise of `sigma` m plus `sigma_per_m2` m per squared metre of depth
    (a stereo camera's grows with z^2: a RealSense D435 gives about 2-5 mm at 0.5-0.7 m), and at depth
    edges (a jump of more than `edge_jump` m to a neighbour) `flying` of the pixels read somewhere between
    the near and the far surface and `holes` of them no depth at all. The default is TARGO's: sigma 2 mm,
    nothing else."""

    sigma: float = 0.002
    sigma_per_m2: float = 0.0
    flying: float = 0.0
    holes: float = 0.0
    edge_jump: float = 0.01


def _neighbours(depth: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The depth (NaN where there is no reading) and its 4 neighbours' (the image border repeated)."""
    d = np.where(depth > 0, depth, np.nan).astype(np.float32)
    pad = np.pad(d, 1, mode="edge")
    return d, [pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]]


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Valid pixels with a 4-neighbour more than `jump` m nearer or farther, or without a reading: where a
    stereo camera mixes the near and the far surface."""
    d, around = _neighbours(depth)
    edge = np.zeros(depth.shape, bool)
    with np.errstate(invalid="ignore"):
        for nb in around:
            edge |= ~(np.abs(nb - d) <= jump)  # NaN (no reading) compares False: an edge
    return edge & (depth > 0)


def add_depth_noise(depth: np.ndarray, noise: float | DepthNoise, rng: np.random.Generator) -> np.ndarray:
    """`noise` (a DepthNoise, or a Gaussian sigma in m) on the valid pixels of a clean depth image. The plain
    Gaussian case draws exactly what it always drew, so seeded scenes keep their noise."""
    n = noise if isinstance(noise, DepthNoise) else DepthNoise(sigma=float(noise))
    if n.sigma <= 0 and n.sigma_per_m2 <= 0 and n.flying <= 0 and n.holes <= 0:
        return depth.copy()
    if n.sigma_per_m2 > 0:
        sigma = (n.sigma + n.sigma_per_m2 * depth.astype(np.float64) ** 2).astype(np.float32)
        noisy = depth + (rng.normal(0.0, 1.0, depth.shape) * sigma).astype(np.float32)
    else:
        noisy = depth + rng.normal(0.0, n.sigma, depth.shape).astype(np.float32)
    noisy[depth <= 0] = 0.0
    if n.flying > 0 or n.holes > 0:
        edges = depth_edges(depth, n.edge_jump)
        u = rng.random(depth.shape)
        flying = edges & (u < n.flying)
        hole = edges & (u >= n.flying) & (u < n.flying + n.holes)
        d, around = _neighbours(depth)
        near, far = np.fmin.reduce([d, *around]), np.fmax.reduce([d, *around])  # NaN only where all are
        mix = rng.random(depth.shape).astype(np.float32)
        noisy[flying] = (near + mix * (far - near))[flying]
        noisy[hole] = 0.0
    return noisy
