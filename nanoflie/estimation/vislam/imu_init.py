"""A real start from the IMU: standstill detection, attitude from gravity, gyro bias.

A vehicle standing on the ground with its motors running is not still in the raw samples: the
gyro reads motor vibration (EuRoC V1_01: a median of 1.5 deg/s, peaks of 17 deg/s) on top of
its bias. The test therefore looks at the samples averaged over ``block_s`` (which removes most
of the vibration): over a window of ``window_s`` the standard deviation of those block means
must stay under ``gyro_std_deg_s`` and ``acc_std_m_s2`` on every axis, the mean specific
force must be gravity (within ``gravity_tol_m_s2``), and the mean rate must be small enough to
be a bias (``max_bias_deg_s``). A sample is at standstill when a window holding it passes.

Over the standstill the mean accelerometer reading is gravity, up in the body frame, which gives
roll and pitch (yaw is not observable and is set to 0), and the mean gyro reading is its bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from nanoflie.core.geometry.rotation import R_to_quat
from nanoflie.estimation.vislam.options import StandstillOptions

GRAVITY = 9.80665




@dataclass(frozen=True)
class ImuStart:
    """What the standstill gives: when, the attitude and the gyro bias."""

    static: np.ndarray  # (N,) bool per IMU sample
    t0: float  # first standstill span (s)
    t1: float
    q_BtoW_wxyz: np.ndarray  # (4,), yaw 0
    roll_pitch_deg: tuple[float, float]
    gyro_bias_rad_s: np.ndarray  # (3,)
    acc_mean_m_s2: np.ndarray  # (3,)

    def moving_between(self, t: np.ndarray, ta: float, tb: float) -> bool:
        """True when an IMU sample in [ta, tb] is not at standstill (or none is there)."""
        sel = (t >= ta) & (t <= tb)
        return bool(not sel.any() or not self.static[sel].all())


def _block_means(x: np.ndarray, n: int) -> np.ndarray:
    """Centred running mean over n samples (edges use what there is)."""
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    k = np.arange(len(x))
    lo = np.clip(k - n // 2, 0, len(x))
    hi = np.clip(k - n // 2 + n, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def standstill(t: np.ndarray, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray,
               options: StandstillOptions | None = None) -> np.ndarray:
    """(N,) bool: IMU samples inside a window that passes the standstill test."""
    o = options or StandstillOptions()
    n = len(t)
    if n < 2:
        return np.zeros(n, bool)
    dt = float(np.median(np.diff(t)))
    nb = max(1, round(o.block_s / dt))
    nw = min(n, max(2, round(o.window_s / dt)))
    g = _block_means(np.degrees(gyro_rad_s), nb)
    a = _block_means(acc_m_s2, nb)
    gw = sliding_window_view(g, nw, axis=0)  # (n - nw + 1, 3, nw)
    aw = sliding_window_view(a, nw, axis=0)
    g_mean, a_mean = gw.mean(axis=2), aw.mean(axis=2)
    ok = (
        (gw.std(axis=2).max(axis=1) <= o.gyro_std_deg_s)
        & (aw.std(axis=2).max(axis=1) <= o.acc_std_m_s2)
        & (np.abs(np.linalg.norm(a_mean, axis=1) - GRAVITY) <= o.gravity_tol_m_s2)
        & (np.linalg.norm(g_mean, axis=1) <= o.max_bias_deg_s)
    )
    static = np.zeros(n, bool)
    for start in np.flatnonzero(ok):
        static[start : start + nw] = True
    return static


def attitude_from_gravity(acc_mean_m_s2: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(R_BtoW, roll, pitch in rad) with yaw 0 from the mean specific force at rest (up in B)."""
    u = np.asarray(acc_mean_m_s2, float)
    u = u / np.linalg.norm(u)
    roll = math.atan2(u[1], u[2])
    pitch = math.atan2(-u[0], math.hypot(u[1], u[2]))
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Ry @ Rx, roll, pitch


def imu_start(t: np.ndarray, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray,
              options: StandstillOptions | None = None) -> ImuStart | None:
    """The first standstill span and what it gives, or None when the IMU never stands still."""
    static = standstill(t, gyro_rad_s, acc_m_s2, options)
    if not static.any():
        return None
    i0 = int(np.argmax(static))
    moving = np.flatnonzero(~static[i0:])
    i1 = i0 + (int(moving[0]) if len(moving) else len(static) - i0)
    acc = acc_m_s2[i0:i1].mean(axis=0)
    R, roll, pitch = attitude_from_gravity(acc)
    return ImuStart(static, float(t[i0]), float(t[i1 - 1]), np.asarray(R_to_quat(R), float),
                    (math.degrees(roll), math.degrees(pitch)), gyro_rad_s[i0:i1].mean(axis=0),
                    acc)


def tilt_error_deg(R_BtoW_est: np.ndarray, R_BtoW_true: np.ndarray) -> float:
    """Angle between the estimated and the true gravity direction in the body frame (deg)."""
    a = R_BtoW_est[2]  # world z in body coordinates: the row of R_BtoW
    b = R_BtoW_true[2]
    return math.degrees(math.acos(float(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b),
                                                -1.0, 1.0))))
