"""Rotation helpers: quaternions (w, x, y, z, MuJoCo's order) and rotation matrices.

Convention. ``R_XtoY`` maps coordinates in frame X to frame Y: ``v_Y = R_XtoY @ v_X`` and
``R_YtoX = R_XtoY.T``. The attitude ``q_WtoB_wxyz`` of :mod:`nanoflie.core.messages` is the rotation
of the body frame expressed in the world frame, so its matrix ``quat_to_R(q_WtoB_wxyz)`` is
``R_BtoW`` (``v_W = R_BtoW @ v_B``; its columns are the body axes in W, as MuJoCo's ``xmat``).
Write ``R_BtoW.T`` for the inverse; no variable is called ``R_WtoB``.

Functions::

    quat_to_R(q_wxyz) -> (3, 3)                 R_BtoW of q_WtoB
    R_to_quat(R) -> (4,)                        the inverse, w >= 0
    quat_mul(a, b) -> (4,)                      Hamilton product a * b
    slerp(q0, q1, u) -> (N, 4)                  shortest-arc interpolation, rows
    quat_from_rpy(roll, pitch, yaw) -> 4 floats ZYX Euler angles (rad) to q_WtoB
    yaw_from_quat(q_wxyz), yaw_from_R(R)        heading of body x about world z, rad
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "quat_to_R",
    "R_to_quat",
    "quat_mul",
    "slerp",
    "quat_from_rpy",
    "yaw_from_quat",
    "yaw_from_R",
]


def quat_to_R(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z; normalised first): ``R_BtoW`` of ``q_WtoB``.

    scipy's, so that the VI-SLAM's rotation prior keeps its regression baselines bit for bit.
    """
    w, x, y, z = q_wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def R_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with ``w >= 0`` of a rotation matrix (orthonormalised)."""
    x, y, z, w = Rotation.from_matrix(np.asarray(R, float).reshape(3, 3)).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of w, x, y, z quaternions (``b`` applied first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (rows), shortest arc, ``u`` in [0, 1].

    ``q0``, ``q1`` are (4,) or (N, 4), ``u`` a scalar or (N,); the result is always (N, 4).
    """
    q0 = np.atleast_2d(np.asarray(q0, dtype=float))
    q1 = np.atleast_2d(np.asarray(q1, dtype=float))
    u = np.asarray(u, dtype=float).reshape(-1, 1)
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad; FLU, so +pitch is nose down) to ``q_WtoB`` (w, x, y, z)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def yaw_from_quat(q_wxyz: np.ndarray) -> float:
    """Heading (rad) of the body x axis about world z, from ``q_WtoB`` (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_from_R(R: np.ndarray) -> float:
    """Heading (rad) of the body x axis about world z, from ``R_BtoW``."""
    return math.atan2(R[1, 0], R[0, 0])
