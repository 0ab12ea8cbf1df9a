"""A start in motion on the raw IMU: relative pose from vision, gyro bias, gravity and scale.

When the estimator has no trustworthy absolute attitude (a raw IMU, ``SlamOptions.rotation:
gyro``), nothing about the rotation is imposed on the images:

* :func:`relative_pose_5pt`: the first map's relative rotation and baseline direction from the
  images alone (the five-point essential matrix in a RANSAC, Nister 2004, through OpenCV),
  so that a gyro bias cannot bias the first triangulation.
* :func:`gyro_bias_from_rotations`: the gyro bias from the tracked (vision) rotations of the
  nodes, the rotation-only step of VINS-Mono's initialisation (Qin et al. 2018, sec. V-B.1):
  ``min_b sum_ij || Log(dR_ij(b)^T R_i^T R_j) ||^2`` with ``dR_ij(b + db) ~ dR_ij(b)
  Exp(J_ij db)``, solved by Gauss-Newton (the Jacobian ``J_ij`` by central differences of the
  preintegration, which keeps one integrator).
* :func:`align_with_gravity`: the visual-inertial alignment of
  :func:`~nanoflie.estimation.vislam.inertial.align_visual_inertial` with the gravity
  direction unknown as well: gravity is ``|g| g_hat`` with ``g_hat`` refined on its tangent
  plane (VINS-Mono's "gravity refinement", two unknowns per iteration), together with the
  inverse scale, the node velocities and the accelerometer bias (ORB-SLAM3's inertial-only
  initialisation solves the same problem with priors).
* :func:`gravity_rotation`: the smallest rotation that turns the estimated gravity onto -z,
  which makes the SLAM frame gravity aligned again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.estimation.vislam.inertial import (
    AlignNode,
    ImuBuffer,
    Preintegrated,
    gyro_rotations,
    preintegrate,
    so3_exp,
)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (the inverse of ``so3_exp``)."""
    c = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-7:
        return 0.5 * w
    if th > math.pi - 1e-4:  # near pi: from the symmetric part
        k = int(np.argmax(np.diag(R)))
        v = (R[:, k] + np.eye(3)[k]) / math.sqrt(max(2.0 * (1.0 + R[k, k]), 1e-12))
        return th * v
    return th / (2.0 * math.sin(th)) * w


# --- the first map's relative pose from the images ------------------------------------------


@dataclass(frozen=True)
class RelativePose:
    R_C1toC0: np.ndarray
    t_C1inC0: np.ndarray  # unit
    inlier_mask: np.ndarray


def relative_pose_5pt(b0: np.ndarray, b1: np.ndarray, threshold: float,
                      rng: np.random.Generator, confidence: float = 0.999
                      ) -> RelativePose | None:
    """Relative pose of camera 1 in camera 0 from unit bearings (``threshold``: 1 - cos).

    OpenCV's RANSAC draws from its own generator; it is seeded from ``rng`` before each call
    so that the same input and seed give the same result.
    """
    front = (b0[:, 2] > 1e-3) & (b1[:, 2] > 1e-3)
    if np.count_nonzero(front) < 8:
        return None
    x0 = (b0[front, :2] / b0[front, 2:]).astype(np.float64)
    x1 = (b1[front, :2] / b1[front, 2:]).astype(np.float64)
    thr = math.tan(math.acos(max(1.0 - threshold, 0.0)))  # on the normalised image plane
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    E, mask = cv2.findEssentialMat(x0, x1, np.eye(3), method=cv2.RANSAC, prob=confidence,
                                   threshold=thr)
    if E is None or E.shape != (3, 3):
        return None
    n, R, t, mask = cv2.recoverPose(E, x0, x1, np.eye(3), mask=mask)
    if n < 8:
        return None
    # x1 = R x0 + t (camera 0 coordinates to camera 1): R_C1toC0 = R^T, c1 = -R^T t
    R_C1toC0 = R.T
    c1 = -R.T @ t.reshape(3)
    inl = np.zeros(len(b0), bool)
    inl[np.flatnonzero(front)] = mask.reshape(-1) > 0
    return RelativePose(R_C1toC0, c1 / np.linalg.norm(c1), inl)


def derotated_parallax_deg(b0: np.ndarray, b1: np.ndarray, R_C1toC0: np.ndarray) -> float:
    """Median angle between bearings of frame 0 and those of frame 1 turned into camera 0."""
    if len(b0) == 0:
        return 0.0
    c = np.sum(b0 * (b1 @ R_C1toC0.T), axis=1)
    return float(np.degrees(np.median(np.arccos(np.clip(c, -1.0, 1.0)))))


# --- gyro bias from the tracked rotations ----------------------------------------------------


@dataclass(frozen=True)
class GyroBiasResult:
    bias: np.ndarray
    rms_deg: float  # rotation residual per pair after the fit
    rms0_deg: float  # before


def _rotation_residuals(nodes: list[AlignNode], buf: ImuBuffer, bias: np.ndarray
                        ) -> np.ndarray:
    r = []
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        dR = preintegrate(buf, a.t, b.t, bias).dR
        r.append(so3_log(dR.T @ a.R_BtoS.T @ b.R_BtoS))
    return np.concatenate(r)


def gyro_bias_from_rotations(nodes: list[AlignNode], buf: ImuBuffer, bias0: np.ndarray,
                             iterations: int = 2, step: float = 1e-3) -> GyroBiasResult:
    """The gyro bias that makes the preintegrated rotations match the nodes' (module doc)."""
    b = np.asarray(bias0, float).copy()
    r0 = _rotation_residuals(nodes, buf, b)
    r = r0
    for _ in range(iterations):
        J = np.empty((len(r), 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = step
            J[:, k] = (_rotation_residuals(nodes, buf, b + e)
                       - _rotation_residuals(nodes, buf, b - e)) / (2 * step)
        db, *_ = np.linalg.lstsq(J, -r, rcond=None)
        b = b + db
        r = _rotation_residuals(nodes, buf, b)
    pairs = max(len(nodes) - 1, 1)
    return GyroBiasResult(b, math.degrees(math.sqrt(float(r @ r) / pairs)),
                          math.degrees(math.sqrt(float(r0 @ r0) / pairs)))


# --- visual-inertial alignment with gravity unknown ------------------------------------------


@dataclass(frozen=True)
class GravityAlignment:
    ok: bool
    scale: float
    scale_std: float
    gravity_S: np.ndarray  # (3,) m/s^2, in the (unaligned) SLAM frame
    velocities_S: np.ndarray
    acc_bias: np.ndarray
    nodes: int
    reason: str = ""


@dataclass(frozen=True)
class AlignWeights:
    acc_sigma: float = 0.02  # m/s^2/sqrt(Hz), with what the model leaves out
    visual_sigma: float = 0.01  # a node position's error, map units
    bias_sigma: float = 0.2  # prior on the accelerometer bias, m/s^2
    rest_sigma: float = 0.02  # m/s, the first node's velocity when the IMU stood still


def tangent_basis(g_hat: np.ndarray) -> np.ndarray:
    """(3, 2): two unit vectors perpendicular to ``g_hat`` and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(g_hat[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(g_hat, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(g_hat, b1)], axis=1)


def _gravity_system(nodes, pres: list[Preintegrated], R, p_CinB, g_hat, lam: float,
                    rest_at_first: bool, w: AlignWeights) -> tuple[np.ndarray, np.ndarray]:
    """Rows in [lambda, u_0..u_n-1, c (3), w (2)]: lambda g = lambda |g| g_hat + B w."""
    n, G = len(nodes), GRAVITY_M_S2
    B = tangent_basis(g_hat)
    m = 1 + 3 * n + 3 + 2
    rows, rhs = [], []
    for i, pre in enumerate(pres):
        dt, Ri, Rj = pre.dt, R[i], R[i + 1]
        Ap, Av = np.zeros((3, m)), np.zeros((3, m))
        Ap[:, 0] = Ri @ pre.alpha + (Rj - Ri) @ p_CinB + 0.5 * dt * dt * G * g_hat
        Ap[:, 1 + 3 * i: 4 + 3 * i] = dt * np.eye(3)
        Ap[:, -5:-2] = Ri @ pre.J_alpha
        Ap[:, -2:] = 0.5 * dt * dt * B
        Av[:, 0] = Ri @ pre.beta + dt * G * g_hat
        Av[:, 1 + 3 * i: 4 + 3 * i] = np.eye(3)
        Av[:, 4 + 3 * i: 7 + 3 * i] = -np.eye(3)
        Av[:, -5:-2] = Ri @ pre.J_beta
        Av[:, -2:] = dt * B
        wp = 1.0 / math.sqrt(2.0 * w.visual_sigma**2 + (lam * w.acc_sigma) ** 2 * dt**3 / 3.0)
        wv = 1.0 / (lam * w.acc_sigma * math.sqrt(dt))
        rows += [wp * Ap, wv * Av]
        rhs += [wp * (nodes[i + 1].p_CinS - nodes[i].p_CinS), np.zeros(3)]
    prior = np.zeros((3, m))
    prior[:, -5:-2] = np.eye(3) / (lam * w.bias_sigma)
    rows.append(prior)
    rhs.append(np.zeros(3))
    if rest_at_first:
        rest = np.zeros((3, m))
        rest[:, 1:4] = np.eye(3) / (lam * w.rest_sigma)
        rows.append(rest)
        rhs.append(np.zeros(3))
    return np.vstack(rows), np.concatenate(rhs)


def _initial_gravity(R: list[np.ndarray], pres: list[Preintegrated]) -> np.ndarray:
    """-g_hat from the mean specific force: sum R_i beta_ij = (v_end - v_0) - g T."""
    f = sum(Ri @ pre.beta for Ri, pre in zip(R[:-1], pres, strict=True))
    return -f / np.linalg.norm(f)


def align_with_gravity(nodes: list[AlignNode], buf: ImuBuffer, p_CinB: np.ndarray,
                       gyro_bias: np.ndarray, *, rest_at_first: bool = False,
                       weights: AlignWeights | None = None, max_rel_std: float = 0.05,
                       iterations: int = 4) -> GravityAlignment:
    """Scale, gravity direction, velocities and accelerometer bias (module docstring)."""
    w = weights or AlignWeights()
    n = len(nodes)
    if n < 4:
        return GravityAlignment(False, math.nan, math.inf, np.full(3, math.nan),
                                np.zeros((n, 3)), np.zeros(3), n, "fewer than 4 nodes")
    pres = [preintegrate(buf, nodes[i].t, nodes[i + 1].t, gyro_bias) for i in range(n - 1)]
    R = gyro_rotations(nodes, pres)
    p_CinB = np.asarray(p_CinB, float)
    g_hat, lam = _initial_gravity(R, pres), 1.0
    for _ in range(iterations):
        A, b = _gravity_system(nodes, pres, R, p_CinB, g_hat, lam, rest_at_first, w)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        if not (math.isfinite(x[0]) and x[0] > 0):
            break
        lam = float(x[0])
        g = GRAVITY_M_S2 * g_hat + tangent_basis(g_hat) @ (x[-2:] / lam)
        g_hat = g / np.linalg.norm(g)
    A, b = _gravity_system(nodes, pres, R, p_CinB, g_hat, lam, rest_at_first, w)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    return _result(A, b, x, n, g_hat, max_rel_std)


def _result(A: np.ndarray, b: np.ndarray, x: np.ndarray, n: int, g_hat: np.ndarray,
            max_rel_std: float) -> GravityAlignment:
    dof = max(len(b) - len(x), 1)
    chi2 = float(np.sum((A @ x - b) ** 2)) / dof
    lam = float(x[0])
    s = 1.0 / lam if lam != 0 else math.inf
    sv = np.linalg.svd(A, compute_uv=False)
    s_std = math.inf
    if sv[-1] > 1e-9 * sv[0] and math.isfinite(s):
        lam_var = max(float(np.linalg.inv(A.T @ A)[0, 0]), 0.0) * max(chi2, 1.0)
        s_std = math.sqrt(lam_var) * s * s
    ok, reason = True, ""
    if not (math.isfinite(s) and s > 0):
        ok, reason = False, f"scale {s:.3g} is not positive"
    elif not math.isfinite(s_std) or s_std > max_rel_std * abs(s):
        ok, reason = False, (f"scale not observable yet: {s:.3g} +/- {s_std:.2g} "
                             f"(more than {100 * max_rel_std:g} %)")
    g = GRAVITY_M_S2 * g_hat + tangent_basis(g_hat) @ (x[-2:] / lam if lam else np.zeros(2))
    k = s if math.isfinite(s) else 0.0
    v = x[1: 1 + 3 * n].reshape(n, 3) * k
    return GravityAlignment(ok, s, s_std, g, v, x[-5:-2] * k, n, reason)


def gravity_rotation(g_S: np.ndarray) -> np.ndarray:
    """The smallest rotation R with ``R g_hat = (0, 0, -1)``."""
    a = np.asarray(g_S, float) / np.linalg.norm(g_S)
    z = np.array([0.0, 0.0, -1.0])
    axis = np.cross(a, z)
    s, c = float(np.linalg.norm(axis)), float(a @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return so3_exp(axis / s * math.atan2(s, c))


def tilt_from_accelerometer(acc_mean_B: np.ndarray) -> np.ndarray:
    """R_BtoS with yaw 0 that puts the mean specific force (up in B) along +z."""
    f = np.asarray(acc_mean_B, float)
    return gravity_rotation(-f)
