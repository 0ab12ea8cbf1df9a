"""The raw IMU in the SLAM: preintegration, the gyro parallax gate, visual-inertial alignment.

* :class:`ImuBuffer` keeps the gyro and accelerometer samples (body frame B, the IMU's) the
  SLAM is fed.
* :func:`preintegrate`: the IMU between two times, relative to the body at the first (Lupton
  and Sukkarieh 2012; Forster et al. 2017, as VINS-Mono and ORB-SLAM3 use it): the rotation
  ``dR`` (B at ``tb`` in B at ``ta``), the position and velocity increments ``alpha``, ``beta``
  and their Jacobians in the accelerometer bias. Each sample is the rate at its own time
  stamp; between two samples the midpoint rule integrates their mean (the gyro), and the
  mean of both ends rotated into B at ``ta`` (the accelerometer), with the ends of the span
  interpolated linearly. Holding a sample until the next one instead would lag the IMU by half
  a sample period (5 ms at 100 Hz).
* :func:`gyro_parallax_deg`: the median angle between matched bearings of two frames after the
  second is turned back by the gyro's rotation between them. A camera that does not move has
  none, whatever the attitude filter does meanwhile.
* :func:`align_visual_inertial`: the closed-form visual-inertial alignment of up-to-scale
  camera poses (VINS-Mono, Qin et al. 2018, sec. V-B; ORB-SLAM3's inertial-only
  initialisation, Campos et al. 2021, solves the same problem with priors): one linear least
  squares problem in the metric scale ``s``, each node's velocity and the accelerometer bias,
  with gravity known in S (the SLAM frame is gravity-aligned by its attitude prior). For nodes
  i, j and body poses ``p_B = s p_C - R_BtoS p_CinB``::

      s (p_Cj - p_Ci) - v_i dt - R_i Ja b = 1/2 g dt^2 + R_i alpha + (R_j - R_i) p_CinB
      v_j - v_i - R_i Jb b = g dt + R_i beta

  It is solved for ``lambda = 1/s``, the velocities ``u = lambda v`` in map units and
  ``c = lambda b`` (the same equations divided by ``s``), so that the measured positions are
  the observations and the regressors come from the IMU alone. With ``s`` on the positions,
  their noise would sit in the regressor and shrink the scale by ``1 / (1 + noise / motion)``
  (errors in variables): 5 mm of white noise on 0.1 s nodes gives -1.4 %, 10 mm -7 %. The node
  rotations ``R_i`` are the gyro's, chained through the preintegrated ``dR`` and turned as a
  whole onto the nodes' own rotations (the least-squares rotation between the two sets). A
  tracked rotation's 0.1-0.4 deg error turns g into a false acceleration of 0.02-0.07 m/s^2 in
  the velocity rows, and the gyro relative to itself has none of it. The rows are weighted by
  the IMU's and the camera's noise (a second pass weights them with the first pass's scale);
  a prior holds the bias near zero and, when the IMU shows a standstill at the first node, its
  velocity at zero. The result carries the standard deviation of ``s``: a scale the motion does
  not make observable is refused.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2

GRAVITY_S = np.array([0.0, 0.0, -GRAVITY_M_S2])  # in S (z up), as the simulated world's


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    th = math.sqrt(float(w @ w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-9:
        return np.eye(3) + K
    K /= th
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


class ImuBuffer:
    """Timestamped gyro (rad/s) and accelerometer (m/s^2) samples in B, oldest first."""

    def __init__(self, horizon_s: float = 30.0):
        self.horizon_s = horizon_s
        self.t: list[float] = []
        self.gyro: list[np.ndarray] = []
        self.acc: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.t)

    def add(self, t: float, gyro: np.ndarray, acc: np.ndarray) -> None:
        if self.t and t <= self.t[-1]:
            return
        self.t.append(float(t))
        self.gyro.append(np.asarray(gyro, float))
        self.acc.append(np.asarray(acc, float))
        if self.t[0] < t - 1.5 * self.horizon_s:  # trim in batches
            k = bisect.bisect_left(self.t, t - self.horizon_s)
            del self.t[:k], self.gyro[:k], self.acc[:k]

    def covers(self, ta: float, tb: float, slack_s: float = 0.05) -> bool:
        return bool(self.t) and self.t[0] <= ta + slack_s and self.t[-1] >= tb - slack_s

    def knots(self, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``ta``, the sample times strictly between, ``tb``; the gyro and accelerometer there
        (interpolated linearly at the ends; held beyond the first and the last sample)."""
        k0 = bisect.bisect_right(self.t, ta)
        k1 = bisect.bisect_left(self.t, tb)
        inner = slice(k0, max(k1, k0))
        ts = np.concatenate(([ta], self.t[inner], [tb]))
        gyro, acc = np.empty((len(ts), 3)), np.empty((len(ts), 3))
        if len(ts) > 2:
            gyro[1:-1], acc[1:-1] = self.gyro[inner], self.acc[inner]
        gyro[0], acc[0] = self._at(ta)
        gyro[-1], acc[-1] = self._at(tb)
        return ts, gyro, acc

    def _at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        k = bisect.bisect_right(self.t, t) - 1
        if k < 0:
            return self.gyro[0], self.acc[0]
        if k >= len(self.t) - 1:
            return self.gyro[-1], self.acc[-1]
        u = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        return ((1.0 - u) * self.gyro[k] + u * self.gyro[k + 1],
                (1.0 - u) * self.acc[k] + u * self.acc[k + 1])


@dataclass(frozen=True)
class Preintegrated:
    dt: float
    dR: np.ndarray  # (3, 3) R_{B_a B_b}
    alpha: np.ndarray  # (3,) in B_a, bias zero
    beta: np.ndarray
    J_alpha: np.ndarray  # (3, 3) d alpha / d b_acc
    J_beta: np.ndarray


def preintegrate(buf: ImuBuffer, ta: float, tb: float,
                 gyro_bias: np.ndarray | None = None) -> Preintegrated:
    """The IMU from ``ta`` to ``tb`` relative to the body at ``ta`` (module docstring)."""
    ts, gyro, acc = buf.knots(ta, tb)
    bg = np.zeros(3) if gyro_bias is None else np.asarray(gyro_bias, float)
    dR = np.eye(3)
    alpha, beta = np.zeros(3), np.zeros(3)
    Ja, Jb = np.zeros((3, 3)), np.zeros((3, 3))
    for k in range(len(ts) - 1):
        dt = ts[k + 1] - ts[k]
        if dt <= 0:
            continue
        dR1 = dR @ so3_exp((0.5 * (gyro[k] + gyro[k + 1]) - bg) * dt)
        a = 0.5 * (dR @ acc[k] + dR1 @ acc[k + 1])
        Rm = 0.5 * (dR + dR1)
        alpha += beta * dt + 0.5 * a * dt * dt
        Ja += Jb * dt - 0.5 * Rm * dt * dt
        beta += a * dt
        Jb -= Rm * dt
        dR = dR1
    return Preintegrated(float(tb - ta), dR, alpha, beta, Ja, Jb)


def gyro_parallax_deg(b0_C: np.ndarray, b1_C: np.ndarray, dR_B: np.ndarray,
                      R_CtoB: np.ndarray) -> float:
    """Median angle (deg) between bearings ``b0_C`` (frame 0) and ``b1_C`` (frame 1) turned
    into camera 0 by the gyro's body rotation ``dR_B`` (B1 in B0)."""
    if len(b0_C) == 0:
        return 0.0
    R_C1toC0 = R_CtoB.T @ dR_B @ R_CtoB
    c = np.sum(b0_C * (b1_C @ R_C1toC0.T), axis=1)
    return float(np.degrees(np.median(np.arccos(np.clip(c, -1.0, 1.0)))))


def rotation_angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


@dataclass(frozen=True)
class AlignNode:
    t: float
    R_BtoS: np.ndarray
    p_CinS: np.ndarray  # up to scale


@dataclass(frozen=True)
class AlignmentResult:
    ok: bool
    scale: float
    scale_std: float
    velocities_S: np.ndarray  # (n, 3), metric
    acc_bias: np.ndarray
    nodes: int
    reason: str = ""


def gyro_rotations(nodes: list[AlignNode], pres: list[Preintegrated]) -> list[np.ndarray]:
    """The nodes' body rotations from the gyro: ``dR`` chained from the first node, turned as
    a whole onto the nodes' own rotations (the rotation nearest to sum R_i D_i^T)."""
    chained = [np.eye(3)]
    for pre in pres:
        chained.append(chained[-1] @ pre.dR)
    M = sum(n.R_BtoS @ D.T for n, D in zip(nodes, chained, strict=True))
    U, _, Vt = np.linalg.svd(M)
    R0 = U @ np.diag([1.0, 1.0, float(np.linalg.det(U @ Vt))]) @ Vt
    return [R0 @ D for D in chained]


def _pair_rows(i: int, n: int, ni: AlignNode, nj: AlignNode, Ri: np.ndarray, Rj: np.ndarray,
               pre: Preintegrated, p_CinB: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray, np.ndarray]:
    """The position and velocity rows (3 each) of one pair; unknowns [lambda, u_0..u_n-1, c]
    (module docstring)."""
    dt, g = pre.dt, GRAVITY_S
    Ap, Av = np.zeros((3, 1 + 3 * n + 3)), np.zeros((3, 1 + 3 * n + 3))
    Ap[:, 0] = 0.5 * g * dt * dt + Ri @ pre.alpha + (Rj - Ri) @ p_CinB
    Ap[:, 1 + 3 * i : 4 + 3 * i] = dt * np.eye(3)
    Ap[:, -3:] = Ri @ pre.J_alpha
    Av[:, 0] = g * dt + Ri @ pre.beta
    Av[:, 1 + 3 * i : 4 + 3 * i] = np.eye(3)
    Av[:, 4 + 3 * i : 7 + 3 * i] = -np.eye(3)
    Av[:, -3:] = Ri @ pre.J_beta
    return Ap, nj.p_CinS - ni.p_CinS, Av, np.zeros(3)


def _solve(nodes: list[AlignNode], pres: list[Preintegrated], R: list[np.ndarray],
           p_CinB: np.ndarray, lam: float, rest_at_first: bool, acc_sigma: float,
           visual_sigma: float, bias_sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The weighted system at the scale ``1 / lam`` (for the weights) and its solution."""
    n = len(nodes)
    rows, rhs = [], []
    for i, pre in enumerate(pres):
        Ap, bp, Av, bv = _pair_rows(i, n, nodes[i], nodes[i + 1], R[i], R[i + 1], pre, p_CinB)
        wp = 1.0 / math.sqrt(2.0 * visual_sigma**2 + (lam * acc_sigma) ** 2 * pre.dt**3 / 3.0)
        wv = 1.0 / (lam * acc_sigma * math.sqrt(pre.dt))
        rows += [wp * Ap, wv * Av]
        rhs += [wp * bp, wv * bv]
    prior = np.zeros((3, 1 + 3 * n + 3))
    prior[:, -3:] = np.eye(3) / (lam * bias_sigma)
    rows.append(prior)
    rhs.append(np.zeros(3))
    if rest_at_first:
        rest = np.zeros((3, 1 + 3 * n + 3))
        rest[:, 1:4] = np.eye(3) / (lam * 0.02)  # 0.02 m/s
        rows.append(rest)
        rhs.append(np.zeros(3))
    A, b = np.vstack(rows), np.concatenate(rhs)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    return A, b, x


def align_visual_inertial(nodes: list[AlignNode], buf: ImuBuffer, p_CinB: np.ndarray, *,
                          gyro_bias: np.ndarray | None = None, rest_at_first: bool = False,
                          acc_sigma: float = 0.05, visual_sigma: float = 0.01,
                          bias_sigma: float = 0.2, max_rel_std: float = 0.05
                          ) -> AlignmentResult:
    """Scale, velocities and accelerometer bias of up-to-scale poses (module docstring).

    ``acc_sigma`` (m/s^2/sqrt(Hz)) is the accelerometer's noise with what the model leaves out
    (tilt of the prior, vibration); ``visual_sigma`` a node position's error in map units.
    """
    n = len(nodes)
    if n < 3:
        return AlignmentResult(False, float("nan"), float("inf"), np.zeros((n, 3)), np.zeros(3),
                               n, "fewer than 3 nodes")
    pres = [preintegrate(buf, nodes[i].t, nodes[i + 1].t, gyro_bias) for i in range(n - 1)]
    R = gyro_rotations(nodes, pres)
    p_CinB = np.asarray(p_CinB, float)
    lam = 1.0
    for _ in range(2):  # the second pass weights the IMU's noise at the first pass's scale
        A, b, x = _solve(nodes, pres, R, p_CinB, lam, rest_at_first, acc_sigma, visual_sigma,
                         bias_sigma)
        if not (math.isfinite(x[0]) and x[0] > 0):
            break
        lam = float(x[0])
    dof = max(len(b) - len(x), 1)
    chi2 = float(np.sum((A @ x - b) ** 2)) / dof
    sv = np.linalg.svd(A, compute_uv=False)
    lam_hat = float(x[0])
    s = 1.0 / lam_hat if lam_hat != 0 else float("inf")
    if sv[-1] <= 1e-9 * sv[0]:  # a direction the motion does not constrain
        s_std = float("inf")
    else:
        lam_var = max(np.linalg.inv(A.T @ A)[0, 0], 0.0) * max(chi2, 1.0)
        s_std = float(math.sqrt(lam_var) * s * s) if math.isfinite(s) else float("inf")
    ok, reason = True, ""
    if s_std > max_rel_std * abs(s) or not math.isfinite(s_std):
        ok, reason = False, (f"scale not observable yet: {s:.3g} +/- {s_std:.2g} "
                             f"(more than {100 * max_rel_std:g} %)")
    elif not (math.isfinite(s) and s > 0):
        ok, reason = False, f"scale {s:.3g} is not positive"
    v = x[1 : 1 + 3 * n].reshape(n, 3) * s
    return AlignmentResult(ok, s, s_std, v, x[-3:] * s, n, reason)
