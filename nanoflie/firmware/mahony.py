"""The Crazyflie's onboard attitude estimate: Mahony's complementary filter (``sensfusion6.c``).

The filter is Mahony, Hamel and Pflimlin (2008) in quaternion form with a proportional and an
integral feedback of the error between the measured and the predicted gravity direction;
the firmware's parameters are twoKp = 0.8 and twoKi = 0.002 at 250 Hz. Inputs are the gyro
in deg/s and the accelerometer in g, body frame X forward, Y left, Z up.

:class:`GyroBiasCalibrator` reproduces the firmware's start-up calibration: the gyro bias is
the mean over a window of samples whose variance is under a threshold (the vehicle at rest).
Until it has a bias, the firmware keeps the motors off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.core.constants import DEG_PER_RAD, RAD_PER_DEG
from nanoflie.core.jit import array_property, njit
from nanoflie.firmware.options import GyroBiasOptions


@dataclass(frozen=True)
class MahonyOptions:
    two_kp: float = 0.8
    two_ki: float = 0.002


class MahonyFilter:
    """Quaternion attitude, q = (w, x, y, z), rotating body vectors into the world frame.

    The state is the float64 array ``s`` = (q0, q1, q2, q3, integral feedback x, y, z), updated
    in place by :func:`mahony_kernel` (also from the simulator's compiled firmware loop).
    """

    def __init__(self, options: MahonyOptions | None = None):
        self.options = options or MahonyOptions()
        self.s = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def reset(self, q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)) -> None:
        self.s[:4] = q_wxyz
        self.s[4:] = 0.0

    def update(
        self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float
    ) -> None:
        """One step: gyro in deg/s, accelerometer in any unit (it is normalised)."""
        o = self.options
        mahony_kernel(
            self.s,
            float(gx),
            float(gy),
            float(gz),
            float(ax),
            float(ay),
            float(az),
            float(dt),
            o.two_kp,
            o.two_ki,
        )

    @property
    def q_wxyz(self) -> tuple[float, float, float, float]:
        s = self.s
        return (float(s[0]), float(s[1]), float(s[2]), float(s[3]))

    def euler_rpy_deg(self) -> tuple[float, float, float]:
        """The firmware's Euler output: roll +right side down, pitch +NOSE UP (legacy), yaw +CCW."""
        return mahony_euler(self.s)


for _i, _name in enumerate(("q0", "q1", "q2", "q3", "ifb_x", "ifb_y", "ifb_z")):
    setattr(MahonyFilter, _name, array_property("s", _i))


@njit
def mahony_kernel(
    s: np.ndarray,
    gx: float,
    gy: float,
    gz: float,
    ax: float,
    ay: float,
    az: float,
    dt: float,
    two_kp: float,
    two_ki: float,
) -> None:
    """One ``sensfusion6`` update of the state array ``s`` (see :class:`MahonyFilter`)."""
    gx *= RAD_PER_DEG
    gy *= RAD_PER_DEG
    gz *= RAD_PER_DEG
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    n2 = ax * ax + ay * ay + az * az
    if n2 > 0.0:
        inv = 1.0 / math.sqrt(n2)
        ax *= inv
        ay *= inv
        az *= inv
        # Half the predicted gravity direction in the body frame.
        vx = q1 * q3 - q0 * q2
        vy = q0 * q1 + q2 * q3
        vz = q0 * q0 - 0.5 + q3 * q3
        ex = ay * vz - az * vy
        ey = az * vx - ax * vz
        ez = ax * vy - ay * vx
        if two_ki > 0.0:
            s[4] += two_ki * ex * dt
            s[5] += two_ki * ey * dt
            s[6] += two_ki * ez * dt
            gx += s[4]
            gy += s[5]
            gz += s[6]
        else:
            s[4] = s[5] = s[6] = 0.0
        gx += two_kp * ex
        gy += two_kp * ey
        gz += two_kp * ez
    h = 0.5 * dt
    gx *= h
    gy *= h
    gz *= h
    n0 = q0 + (-q1 * gx - q2 * gy - q3 * gz)
    n1 = q1 + (q0 * gx + q2 * gz - q3 * gy)
    n2q = q2 + (q0 * gy - q1 * gz + q3 * gx)
    n3 = q3 + (q0 * gz + q1 * gy - q2 * gx)
    inv = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2q * n2q + n3 * n3)
    s[0] = n0 * inv
    s[1] = n1 * inv
    s[2] = n2q * inv
    s[3] = n3 * inv


@njit
def mahony_euler(s: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch (legacy +nose up) and yaw in degrees from the state array ``s``."""
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    gx = 2.0 * (q1 * q3 - q0 * q2)
    gy = 2.0 * (q0 * q1 + q2 * q3)
    gz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    gx = max(-1.0, min(1.0, gx))
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * DEG_PER_RAD
    pitch = math.asin(gx) * DEG_PER_RAD
    roll = math.atan2(gy, gz) * DEG_PER_RAD
    return roll, pitch, yaw




class GyroBiasCalibrator:
    """Finds the gyro bias from a window of samples at rest (a variance test)."""

    def __init__(self, options: GyroBiasOptions | None = None):
        self.options = options or GyroBiasOptions()
        self._buf: list[tuple[float, float, float]] = []
        self.bias: tuple[float, float, float] | None = None

    @property
    def calibrated(self) -> bool:
        return self.bias is not None

    def add(self, gx: float, gy: float, gz: float) -> bool:
        """Feed one raw gyro sample (deg/s); returns True once the bias is known."""
        if self.bias is not None:
            return True
        self._buf.append((gx, gy, gz))
        n = self.options.window
        if len(self._buf) < n:
            return False
        sx = sy = sz = 0.0
        for x, y, z in self._buf:
            sx += x
            sy += y
            sz += z
        mx, my, mz = sx / n, sy / n, sz / n
        vx = vy = vz = 0.0
        for x, y, z in self._buf:
            vx += (x - mx) ** 2
            vy += (y - my) ** 2
            vz += (z - mz) ** 2
        lim = self.options.max_variance_deg2_s2 * n
        if vx < lim and vy < lim and vz < lim:
            self.bias = (mx, my, mz)
            self._buf.clear()
            return True
        self._buf.clear()  # moved: start a new window
        return False
