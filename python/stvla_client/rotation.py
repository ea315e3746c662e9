"""Roll-pitch-yaw to axis-angle, as transforms3d's ``euler2axangle(r, p, y, 'sxyz')``."""

import numpy as np


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Static-axes x-y-z Euler angles to a rotation matrix: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_to_axangle(m: np.ndarray) -> np.ndarray:
    """A rotation matrix to a rotation vector (axis * angle, angle in [0, pi])."""
    cos = np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    if angle < 1e-12:
        return np.zeros(3)
    if np.pi - angle < 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        d = np.sqrt(np.maximum((np.diag(m) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(d))
        axis = m[:, i] + np.eye(3)[:, i]
        axis = axis / np.linalg.norm(axis)
        return axis * angle
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / (2.0 * np.sin(angle))
    return axis * angle


def euler_to_axangle(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Roll-pitch-yaw (static x-y-z) to a rotation vector."""
    return matrix_to_axangle(euler_to_matrix(roll, pitch, yaw))
