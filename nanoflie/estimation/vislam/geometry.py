"""Geometry of the monocular VI-SLAM on unit bearing vectors (thesis sec. 4.1.6-4.1.10).

API (all pure numpy; bearings are unit (N, 3) arrays; ``R_AtoB`` maps A coordinates to B,
``p_AinB`` is A's origin in B, so ``x_B = R_AtoB @ x_A + p_AinB``)::

    angular_error(b_obs, b_pred) -> (N,)                   1 - cos(alpha), eq. 4.16
    angle_threshold_to_error(deg) -> float                 1 - cos(deg)
    pixel_threshold_to_error(px, focal_px) -> float        eq. 4.18
    angular_disparity(b0, b1, R_C1toC0) -> (N,) DEGREES    angle between b0 and R b1
    ransac_iterations(inlier_ratio, sample_size, confidence=0.99, max_iter=1000) -> int
    relative_translation_2pt(b0, b1, R_C1toC0) -> t_C1inC0 (3,) unit | None
    relative_translation_errors(b0, b1, R_C1toC0, t_C1inC0) -> (N,) 1 - cos
    ransac_relative_translation(b0, b1, R_C1toC0, threshold, rng, options=None)
        -> RelativeTranslationResult(t_C1inC0 | None, inlier_mask, n_iter, R_C1toC0); .ok
           (unpacks as the first three; R_C1toC0 is the input unless refine_rotation)
    refine_relative_pose(b0, b1, R0, t0, iterations=10, huber=None)
        -> RelativeRefinement(R_C1toC0, t_C1inC0, cost, iterations) | None
    relative_pose(R_C0toW, p_C0inW, R_C1toW, p_C1inW) -> (R_C1toC0, p_C1inC0)
    triangulate_midpoint(b0, b1, R_C1toC0, t_C1inC0, min_parallax_deg=1.0, ...)
        -> Triangulation(points_C0 (N, 3) NaN where invalid, valid (N,))
    absolute_pose_2pt(b_C, p_W, R_CtoW) -> p_CinW (3,) | None
    absolute_pose_errors(b_C, p_W, R_CtoW, p_CinW) -> (N,) 1 - cos, eq. 4.19
    p3p(b_C, p_W) -> list of (R_CtoW, p_CinW)              3 points, OpenCV's P3P, z > 0 only
    ransac_absolute_pose(b_C, p_W, R_prior, threshold, rng, options=None)
        -> AbsolutePoseResult(R_CtoW | None, p_CinW | None, inlier_mask, n_iter, used_p3p); .ok
    refine_pose(b_C, p_W, R0, p0, iterations=10, huber=None, method="lm" | "scipy")
        -> PoseRefinement(R_CtoW, p_CinW, cost, iterations) | None

Thresholds are in the error's unit (1 - cos); make them with :func:`angle_threshold_to_error`.
Failures (too few points, zero baseline, parallel rays, points at a camera centre) give None or
``ok == False``, never a garbage model; malformed shapes raise ValueError. The results unpack:
``t, inliers, n_iter = ransac_relative_translation(...)``.

``refine_*`` and their result tuples live in :mod:`nanoflie.estimation.vislam.refine`; the
``ransac_*`` names and the frozen option classes live in
:mod:`nanoflie.estimation.vislam.ransac`; both are re-exported here. The RANSAC options:
``RansacOptions`` (confidence, max_iter, batch_size); ``RelativeTranslationOptions`` (ransac,
min_parallax_deg, min_inliers, refine, refine_rotation, prior_error_deg);
``AbsolutePoseOptions`` (ransac, p3p_ransac, prior_error_deg, min_inliers, min_inlier_ratio,
p3p_fallback, p3p_min_z, refine, refine_iterations).

The relative inlier mask includes low-parallax pairs that agree with the rotation: triangulate
with a parallax check. The absolute pose accepts a prior off by up to ``prior_error_deg``
(1 deg) and LM corrects it. For initialisation on an IMU rotation that may be a degree or so
off, set ``RelativeTranslationOptions(refine_rotation=True, prior_error_deg=1.0)`` and
triangulate with the result's ``R_C1toC0`` (t goes with it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "Triangulation",
    "absolute_pose_2pt",
    "absolute_pose_errors",
    "angle_threshold_to_error",
    "angular_disparity",
    "angular_error",
    "p3p",
    "pixel_threshold_to_error",
    "relative_pose",
    "relative_translation_2pt",
    "relative_translation_errors",
    "triangulate_midpoint",
]

TINY = 1e-12


def check_vectors(x: np.ndarray, name: str) -> np.ndarray:
    """``x`` as float64 (N, 3); ValueError naming ``name`` otherwise."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    return a


def check_pairs(a: np.ndarray, b: np.ndarray, na: str, nb: str) -> tuple[np.ndarray, np.ndarray]:
    """Two (N, 3) arrays of equal length, or ValueError naming them."""
    a, b = check_vectors(a, na), check_vectors(b, nb)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"{na} and {nb} differ in length: {a.shape[0]} vs {b.shape[0]}")
    return a, b


def check_rotation(R: np.ndarray, name: str) -> np.ndarray:
    """``R`` as a float64 3x3 array, or ValueError naming ``name``."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be 3x3, got {R.shape}")
    return R


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), TINY)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` over the last axis of 3-vectors, with broadcasting, minus its overhead."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (3,) -> 3x3 rotation."""
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * K @ K


# --- errors and disparity ---------------------------------------------------------------------


def angular_error(b_obs: np.ndarray, b_pred: np.ndarray) -> np.ndarray:
    """``1 - cos(alpha)`` between unit bearings, eq. 4.16; broadcasts over leading axes."""
    d = np.sum(np.asarray(b_obs, dtype=np.float64) * np.asarray(b_pred, dtype=np.float64), -1)
    return np.clip(1.0 - d, 0.0, 2.0)


def angle_threshold_to_error(deg: float) -> float:
    """Error threshold ``1 - cos(deg)`` for a cone of half-angle ``deg`` degrees."""
    return 1.0 - math.cos(math.radians(deg))


def pixel_threshold_to_error(px: float, focal_px: float) -> float:
    """Eq. 4.18: ``1 - cos(atan(px / f))``."""
    return 1.0 - math.cos(math.atan2(px, focal_px))


def angular_disparity(b0: np.ndarray, b1: np.ndarray, R_C1toC0: np.ndarray) -> np.ndarray:
    """Angle in DEGREES between ``b0`` and ``R_C1toC0 @ b1`` (un-rotated bearings), (N,)."""
    b0, b1 = check_pairs(b0, b1, "b0", "b1")
    r1 = b1 @ check_rotation(R_C1toC0, "R_C1toC0").T
    sin = np.linalg.norm(cross(b0, r1), axis=1)
    return np.degrees(np.arctan2(sin, np.sum(b0 * r1, axis=1)))


# --- relative translation with a known rotation (Kneip et al. 2011) ---------------------------


def midpoint_depth_numerators(
    b0: np.ndarray, r1: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Midpoint depths times ``1 - c^2`` for ``lam0 b0 = lam1 r1 + t``; t may be (3,) or (H, 3)."""
    c = np.sum(b0 * r1, axis=1)
    bt0 = t @ b0.T
    bt1 = t @ r1.T
    return bt0 - c * bt1, c * bt0 - bt1, 1.0 - c * c


def relative_translation_2pt(
    b0: np.ndarray, b1: np.ndarray, R_C1toC0: np.ndarray, min_sin: float = 1e-6
) -> np.ndarray | None:
    """Unit direction of camera 1's centre in camera 0, from N >= 2 correspondences.

    Each pair spans an epipolar plane with normal ``n_i = b0_i x R b1_i`` (eq. 4.25) that
    contains t; two planes intersect in ``n_1 x n_2`` (eq. 4.26), more are solved by SVD. The
    sign puts most points in front of both cameras (midpoint depths > 0). None when the planes
    are (nearly) undefined or identical: zero baseline, parallel or epipole-aligned rays.
    """
    b0, b1 = check_pairs(b0, b1, "b0", "b1")
    if b0.shape[0] < 2:
        return None
    r1 = b1 @ check_rotation(R_C1toC0, "R_C1toC0").T
    n = cross(b0, r1)
    norms = np.linalg.norm(n, axis=1)
    if np.count_nonzero(norms > min_sin) < 2:
        return None
    if b0.shape[0] == 2:
        d = cross(n[0], n[1])
        if np.linalg.norm(d) <= min_sin * norms[0] * norms[1]:
            return None
        t = d / np.linalg.norm(d)
    else:
        _, s, vt = np.linalg.svd(n, full_matrices=False)
        if s[1] <= min_sin * s[0]:
            return None
        t = vt[2]
    num0, num1, _ = midpoint_depth_numerators(b0, r1, t)
    front = np.count_nonzero((num0 > 0) & (num1 > 0))
    back = np.count_nonzero((num0 < 0) & (num1 < 0))
    if front == back == 0:
        return None
    return t if front >= back else -t


def epipolar_errors_batch(b0: np.ndarray, r1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """1 - cos of the larger angle of b0 / r1 off the other ray's epipolar plane; t (H, 3)."""
    triple = np.abs(t @ cross(r1, b0).T)
    s0 = np.sqrt(np.maximum(1.0 - (t @ r1.T) ** 2, 0.0))  # |t x r1| for unit vectors
    s1 = np.sqrt(np.maximum(1.0 - (t @ b0.T) ** 2, 0.0))
    s = np.minimum(triple / np.maximum(np.minimum(s0, s1), TINY), 1.0)
    return s * s / (1.0 + np.sqrt(1.0 - s * s))  # 1 - sqrt(1 - s^2), stable


def relative_translation_errors(
    b0: np.ndarray, b1: np.ndarray, R_C1toC0: np.ndarray, t_C1inC0: np.ndarray
) -> np.ndarray:
    """Per-correspondence epipolar error, 1 - cos of the ray-to-plane angle, (N,)."""
    b0, b1 = check_pairs(b0, b1, "b0", "b1")
    r1 = b1 @ check_rotation(R_C1toC0, "R_C1toC0").T
    t = _normalise(np.asarray(t_C1inC0, dtype=np.float64).reshape(1, 3))
    return epipolar_errors_batch(b0, r1, t)[0]


# --- triangulation ------------------------------------------------------------------------------


def relative_pose(
    R_C0toW: np.ndarray, p_C0inW: np.ndarray, R_C1toW: np.ndarray, p_C1inW: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Two world poses -> (R_C1toC0, p_C1inC0)."""
    R0 = check_rotation(R_C0toW, "R_C0toW")
    R1 = check_rotation(R_C1toW, "R_C1toW")
    p1 = np.asarray(p_C1inW, dtype=np.float64) - np.asarray(p_C0inW, dtype=np.float64)
    return R0.T @ R1, R0.T @ p1


class Triangulation(NamedTuple):
    """Points in camera 0 (NaN rows where invalid) and the valid mask."""

    points_C0: np.ndarray
    valid: np.ndarray


def triangulate_midpoint(
    b0: np.ndarray,
    b1: np.ndarray,
    R_C1toC0: np.ndarray,
    t_C1inC0: np.ndarray,
    min_parallax_deg: float = 1.0,
    min_depth: float = 1e-6,
    max_error: float | None = None,
) -> Triangulation:
    """Midpoint of the closest points of the rays ``lam0 b0`` and ``t + lam1 R b1``.

    Valid where the parallax is at least ``min_parallax_deg``, both depths exceed
    ``min_depth`` (in t's unit) and, if ``max_error`` is given, both reprojection errors
    (1 - cos) are below it. A zero baseline makes every point invalid.
    """
    b0, b1 = check_pairs(b0, b1, "b0", "b1")
    R = check_rotation(R_C1toC0, "R_C1toC0")
    t = np.asarray(t_C1inC0, dtype=np.float64).reshape(3)
    r1 = b1 @ R.T
    num0, num1, den = midpoint_depth_numerators(b0, r1, t)
    par = np.sqrt(np.maximum(den, 0.0))  # sin of the parallax
    safe = np.where(par > TINY, den, 1.0)
    lam0, lam1 = num0 / safe, num1 / safe
    pts = 0.5 * (lam0[:, None] * b0 + lam1[:, None] * r1 + t)
    valid = (par >= math.sin(math.radians(min_parallax_deg))) & (par > TINY)
    valid &= (lam0 > min_depth) & (lam1 > min_depth) & (np.sum(b0 * r1, axis=1) > -1.0)
    if max_error is not None:
        e0 = angular_error(b0, _normalise(pts))
        e1 = angular_error(r1, _normalise(pts - t))
        valid &= (e0 < max_error) & (e1 < max_error)
    pts[~valid] = np.nan
    return Triangulation(pts, valid)


# --- absolute pose ------------------------------------------------------------------------------


def absolute_pose_errors(
    b_C: np.ndarray, p_W: np.ndarray, R_CtoW: np.ndarray, p_CinW: np.ndarray
) -> np.ndarray:
    """Eq. 4.19: 1 - cos between each bearing and its landmark seen from the pose, (N,)."""
    b_C, p_W = check_pairs(b_C, p_W, "b_C", "p_W")
    x_C = (p_W - np.asarray(p_CinW, dtype=np.float64).reshape(1, 3)) @ check_rotation(R_CtoW, "R")
    return angular_error(b_C, _normalise(x_C))


def absolute_pose_2pt(
    b_C: np.ndarray, p_W: np.ndarray, R_CtoW: np.ndarray, min_depth: float = 1e-9
) -> np.ndarray | None:
    """Camera centre in W from N >= 2 bearing-landmark pairs and a known rotation.

    Least squares on ``(I - d d^T)(p_W - c) = 0`` with ``d = R_CtoW b_C`` (the landmark lies on
    the ray). None when the rays are (nearly) parallel or a landmark is not in front of the
    camera (depth <= ``min_depth``), including one at the camera centre.
    """
    b_C, p_W = check_pairs(b_C, p_W, "b_C", "p_W")
    if b_C.shape[0] < 2:
        return None
    d = b_C @ check_rotation(R_CtoW, "R_CtoW").T
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A = proj.sum(axis=0)
    w = np.linalg.eigvalsh(A)
    if w[0] <= 1e-10 * w[2]:
        return None
    c = np.linalg.solve(A, np.einsum("nij,nj->i", proj, p_W))
    depth = np.sum((p_W - c) * d, axis=1)
    scale = max(float(np.max(np.linalg.norm(p_W - c, axis=1))), TINY)
    if np.any(depth <= min_depth * scale):
        return None
    return c


def p3p(b_C: np.ndarray, p_W: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to four (R_CtoW, p_CinW) from 3 pairs, via cv2.solveP3P on x/z, y/z (needs z > 0)."""
    import cv2

    b_C, p_W = check_pairs(b_C, p_W, "b_C", "p_W")
    if b_C.shape[0] != 3 or np.any(b_C[:, 2] <= TINY):
        return []
    if np.linalg.norm(cross(p_W[1] - p_W[0], p_W[2] - p_W[0])) <= 1e-9 * max(
        float(np.sum((p_W - p_W[0]) ** 2)), TINY
    ):
        return []  # collinear landmarks
    uv = b_C[:, :2] / b_C[:, 2:3]
    n, rvecs, tvecs = cv2.solveP3P(p_W, uv, np.eye(3), None, flags=cv2.SOLVEPNP_P3P)
    out = []
    for rv, tv in zip(rvecs[:n], tvecs[:n], strict=False):
        R_WtoC = cv2.Rodrigues(np.asarray(rv, dtype=np.float64))[0]
        out.append((R_WtoC.T, -R_WtoC.T @ np.asarray(tv, dtype=np.float64).reshape(3)))
    return out
