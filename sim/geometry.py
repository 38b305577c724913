"""Rigid-transform helpers (4×4 homogeneous matrices, metres and radians), built on scipy's ``Rotation``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_pose(position: np.ndarray | list[float], rotation: Rotation | np.ndarray | None = None) -> np.ndarray:
    """A 4×4 transform from a position (m) and a rotation (``Rotation`` or 3×3 matrix; identity if None)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation.as_matrix() if isinstance(rotation, Rotation) else np.asarray(rotation, float)
    T[:3, 3] = np.asarray(position, float)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def pose_to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and unit quaternion (w, x, y, z) with w ≥ 0 of a rigid 4×4 transform."""
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    q = np.array([w, x, y, z])
    if q[0] < 0:
        q = -q
    return T[:3, 3].copy(), q


def pos_quat_to_pose(position: np.ndarray | list[float], quat_wxyz: np.ndarray | list[float]) -> np.ndarray:
    """The 4×4 transform of a position (m) and a quaternion (w, x, y, z)."""
    w, x, y, z = quat_wxyz
    return make_pose(position, Rotation.from_quat([x, y, z, w]))


def check_rigid(T: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as a float 4×4 array if it is a finite rigid transform, else raise ``ValueError``."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("pose must be a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=tol * 1e3) or np.linalg.det(R) < 0.5:
        raise ValueError("pose rotation is not orthonormal with det +1")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=tol):
        raise ValueError("pose last row must be [0, 0, 0, 1]")
    return T
