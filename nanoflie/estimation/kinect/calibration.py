"""Kinect extrinsic calibration: the rigid T_KtoW from matched points (Kabsch / Umeyama, no scale).

Fly the vehicle through the Kinect's view while a reference (mocap, or known waypoints) gives
p_W; pair each Kinect detection p_K with the reference at its capture time and fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nanoflie.core.errors import NanoflieError


class CalibrationError(NanoflieError):
    """The point sets cannot determine a rigid transform."""


@dataclass(frozen=True, slots=True)
class ExtrinsicFit:
    T_KtoW: np.ndarray  # (4, 4): p_W = T_KtoW @ [p_K, 1]
    rmse_m: float
    residuals_m: np.ndarray  # (N,) distance per pair after the fit


def estimate_extrinsic(p_K: np.ndarray, p_W: np.ndarray) -> ExtrinsicFit:
    """Least-squares rigid transform with p_W ~ R p_K + t (Umeyama 1991 without scale)."""
    a = np.asarray(p_K, float)
    b = np.asarray(p_W, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise CalibrationError(f"p_K and p_W must both be (N, 3); got {a.shape} and {b.shape}")
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    a, b = a[ok], b[ok]
    if len(a) < 3:
        raise CalibrationError(f"need at least 3 finite point pairs, got {len(a)}")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ca, b - cb
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[1] < 1e-6 * max(sv[0], 1e-12):
        raise CalibrationError("the points are (nearly) collinear: fly a path that spans at "
                               "least two directions (e.g. a square) in view of the Kinect")
    U, _, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    t = cb - R @ ca
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    res = np.linalg.norm(a @ R.T + t - b, axis=1)
    return ExtrinsicFit(T_KtoW=T, rmse_m=float(np.sqrt(np.mean(res**2))), residuals_m=res)
