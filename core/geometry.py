"""4x4 homogeneous transforms as float64 numpy arrays (`T_a_b` maps points in frame b to frame a)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation


def pose(rotation: Rotation | np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Build T from a Rotation (or a 3x3 matrix) and a translation."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation.as_matrix() if isinstance(rotation, Rotation) else np.asarray(rotation, float)
    T[:3, 3] = translation
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T: np.ndarray, points: ArrayLike) -> np.ndarray:
    """Apply T to an (N, 3) array of points."""
    points = np.asarray(points, float)
    return points @ T[:3, :3].T + T[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_cam of an OpenCV camera (x right, y down, z forward) at `eye` looking at `target`."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along `up`
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pose(np.column_stack([x, y, z]), eye)


def spherical_camera(origin, radius: float, theta: float, phi: float) -> np.ndarray:
    """T_world_cam on a sphere around `origin` (theta from vertical, phi azimuth), looking at it: VGN's camera."""
    origin = np.asarray(origin, float)
    eye = origin + radius * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    return look_at(eye, origin)


def to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion x y z w) for file boundaries and PyBullet."""
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def from_pos_quat(position, quat_xyzw) -> np.ndarray:
    return pose(Rotation.from_quat(quat_xyzw), position)


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in radians of the rotation between two rotation matrices."""
    return float(Rotation.from_matrix(R_a.T @ R_b).magnitude())


def rounded(v: np.ndarray, digits: int) -> list[float]:
    """A vector rounded for a message; Python's round, since np.round overflows (a warning) on huge entries."""
    return [round(float(x), digits) for x in np.ravel(v)]


def rigid_violation(T: np.ndarray, tol: float = 1e-6) -> str | None:
    """Why a finite 4x4 matrix is not a rigid transform (None when it is): the bottom row must be 0 0 0 1
    and the rotation block orthonormal with determinant +1 (a reflection or a scaling is no pose)."""
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=tol, rtol=0.0):
        return f"not a rigid transform: bottom row {rounded(T[3], 4)}, not [0, 0, 0, 1]"
    R = T[:3, :3]
    # no rotation has an entry beyond 1: tested first, it also keeps R.T @ R from overflowing
    orthonormal = np.abs(R).max() <= 1.0 + tol and np.allclose(R.T @ R, np.eye(3), atol=tol, rtol=0.0)
    if not orthonormal or np.linalg.det(R) <= 0:
        return "not a rigid transform: the rotation block is not orthonormal with determinant +1"
    return None
