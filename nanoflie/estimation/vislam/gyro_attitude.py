"""The rotation prior of ``SlamOptions.rotation: gyro``: the gyro chained from the last frame
the images placed.

With a raw IMU there is no attitude filter to trust: its tilt is off by the accelerations it
cannot tell from gravity, and its heading by the gyro bias. Here the rotation of a frame is the
last tracked frame's rotation (the images' estimate, refined by the tracker) turned by the
gyro's rotation since then, with the current gyro-bias estimate removed. Over one frame period
a bias error of 0.08 rad/s is 0.2 deg, well inside the tracker's gate, and the images correct
it at every frame. Before the first map the chain starts from the accelerometer's tilt at the
first frame (or from the onboard attitude when one is fed), whose error the visual-inertial
alignment removes once it has estimated gravity (vislam/motion_start.py).
"""

from __future__ import annotations

import numpy as np

from nanoflie.estimation.vislam.inertial import ImuBuffer, preintegrate
from nanoflie.estimation.vislam.motion_start import tilt_from_accelerometer


class GyroAttitude:
    """R_BtoS at a time from a seated reference (t, R_BtoS) and the gyro since then."""

    def __init__(self, buf: ImuBuffer, acc_window_s: float = 0.05):
        self.buf = buf
        self.bias = np.zeros(3)
        self.acc_window_s = acc_window_s
        self.t_ref: float | None = None
        self.R_ref: np.ndarray | None = None

    @property
    def seated(self) -> bool:
        return self.t_ref is not None

    def seat(self, t: float, R_BtoS: np.ndarray) -> None:
        self.t_ref, self.R_ref = float(t), np.asarray(R_BtoS, float).copy()

    def turn(self, R_fix: np.ndarray) -> None:
        """The SLAM frame turned by ``R_fix`` (gravity found): the reference with it."""
        if self.R_ref is not None:
            self.R_ref = R_fix @ self.R_ref

    def tilt_at(self, t: float) -> np.ndarray | None:
        """R_BtoS from the mean accelerometer around ``t`` (yaw arbitrary), or None."""
        ts = np.asarray(self.buf.t)
        sel = np.abs(ts - t) <= self.acc_window_s
        if np.count_nonzero(sel) < 2:
            return None
        acc = np.asarray(self.buf.acc)[sel].mean(axis=0)
        if not np.linalg.norm(acc) > 0:
            return None
        return tilt_from_accelerometer(acc)

    def at(self, t: float) -> np.ndarray | None:
        """R_BtoS at ``t``; None when the IMU does not cover the span from the reference."""
        if self.t_ref is None or self.R_ref is None:
            return None
        ta, tb = sorted((self.t_ref, float(t)))
        if not self.buf.covers(ta, tb):
            return None
        dR = preintegrate(self.buf, ta, tb, self.bias).dR
        return self.R_ref @ (dR if t >= self.t_ref else dR.T)
