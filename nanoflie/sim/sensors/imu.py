"""MPU-6050 gyro and accelerometer noise, biases and thrust-dependent vibration.

Noise densities (datasheet): gyro 0.005 deg/s/sqrt(Hz), accelerometer 400 ug/sqrt(Hz); the
discrete standard deviation at sample rate fs is density * sqrt(fs). Zero-rate offsets are drawn
per flight (up to tens of deg/s on a real part) and wander slowly; the firmware calibrates them
away at rest. Motor vibration adds accelerometer noise that grows with thrust so that the total
reaches about 0.1 m/s^2 std at hover throttle (thesis fig. 7.4), and a smaller gyro part.
"""

from __future__ import annotations

import math

import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2, RAD_PER_DEG
from nanoflie.core.jit import njit
from nanoflie.sim.sensors.options import ImuOptions


class ImuNoise:
    """Adds noise to ideal body-frame gyro (rad/s) and accelerometer (m/s^2) readings.

    The biases and the noise scales are the float64 array ``p`` (gyro bias x y z, accelerometer
    bias x y z, bias walk step, gyro sigma, gyro vibration, accelerometer sigma, accelerometer
    vibration), updated in place by :func:`imu_kernel`. Normal draws come in blocks of 4096
    rows of 9 (six noises and three bias-walk steps per sample).
    """

    def __init__(self, opts: ImuOptions, rng: np.random.Generator, rate_hz: float):
        self.opts = opts
        self.rng = rng
        self.rate_hz = rate_hz
        on = 1.0 if opts.noise else 0.0
        b = rng.standard_normal(6)
        self.p = np.array(
            [
                *(on * opts.gyro_bias_std_deg_s * RAD_PER_DEG * float(x) for x in b[:3]),
                *(on * opts.acc_bias_std_m_s2 * float(x) for x in b[3:]),
                on * opts.gyro_bias_walk_deg_s_rts * RAD_PER_DEG / math.sqrt(rate_hz),
                on * opts.gyro_density_deg_s_rthz * RAD_PER_DEG * math.sqrt(rate_hz),
                on * opts.vibration_gyro_std_deg_s * RAD_PER_DEG,
                on * opts.acc_density_ug_rthz * 1e-6 * GRAVITY_M_S2 * math.sqrt(rate_hz),
                on * opts.vibration_acc_std_m_s2,
            ]
        )
        self.buf = np.empty((0, 9))
        self.i = 0

    @property
    def gyro_bias(self) -> list[float]:
        """Current zero-rate offsets, rad/s."""
        return self.p[0:3].tolist()

    @property
    def acc_bias(self) -> list[float]:
        """Accelerometer biases, m/s^2."""
        return self.p[3:6].tolist()

    @property
    def gyro_sigma(self) -> float:
        return float(self.p[7])

    @property
    def acc_sigma(self) -> float:
        return float(self.p[9])

    def next_row(self) -> np.ndarray:
        """The normal draws for the next sample (refilling the block when it runs out)."""
        if self.i >= len(self.buf):
            self.buf = self.rng.standard_normal((4096, 9))
            self.i = 0
        row = self.buf[self.i]
        self.i += 1
        return row

    def apply(
        self, gyro: list[float], acc: list[float], thrust_ratio: float
    ) -> tuple[list[float], list[float]]:
        """``thrust_ratio`` is total thrust / hover thrust (0 with motors off)."""
        o = self.apply6(gyro[0], gyro[1], gyro[2], acc[0], acc[1], acc[2], thrust_ratio)
        return [o[0], o[1], o[2]], [o[3], o[4], o[5]]

    def apply6(
        self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, thrust_ratio: float
    ) -> tuple[float, float, float, float, float, float]:
        """:meth:`apply` on six scalars (gyro rad/s, accelerometer m/s^2)."""
        return imu_kernel(
            self.next_row(),
            self.p,
            float(gx),
            float(gy),
            float(gz),
            float(ax),
            float(ay),
            float(az),
            float(thrust_ratio),
        )


@njit
def imu_kernel(
    n: np.ndarray,
    p: np.ndarray,
    gx: float,
    gy: float,
    gz: float,
    ax: float,
    ay: float,
    az: float,
    thrust_ratio: float,
) -> tuple[float, float, float, float, float, float]:
    """One noisy sample from the draws ``n`` (9) and the state ``p`` (see :class:`ImuNoise`)."""
    w = p[6]
    p[0] += w * n[6]
    p[1] += w * n[7]
    p[2] += w * n[8]
    vr = thrust_ratio if thrust_ratio > 0.0 else 0.0
    sg = math.hypot(p[7], p[8] * vr)
    sa = math.hypot(p[9], p[10] * vr)
    return (
        gx + p[0] + sg * n[0],
        gy + p[1] + sg * n[1],
        gz + p[2] + sg * n[2],
        ax + p[3] + sa * n[3],
        ay + p[4] + sa * n[4],
        az + p[5] + sa * n[5],
    )
