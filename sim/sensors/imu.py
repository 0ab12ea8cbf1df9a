"""MPU-6050 gyro and accelerometer noise, biases and thrust-dependent vibration.

Noise densities (datasheet): gyro 0.005 deg/s/sqrt(Hz), accelerometer 400 ug/sqrt(Hz); the
discrete standard deviation at sample rate fs is density * sqrt(fs). Zero-rate offsets are drawn
per flight (up to tens of deg/s on a real part) and wander slowly; the firmware calibrates them
away at rest. Motor vibration adds accelerometer noise that grows with thrust so that the total
reaches about 0.1 m/s^2 std at hover throttle (thesis fig. 7.4), and a smaller gyro part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.config import bounded

DEG = math.pi / 180.0
G = 9.80665


@dataclass(frozen=True)
class ImuOptions:
    noise: bool = True
    gyro_density_deg_s_rthz: float = bounded(0.005, 0.0, 1.0)
    acc_density_ug_rthz: float = bounded(400.0, 0.0, 1e5)
    gyro_bias_std_deg_s: float = bounded(2.0, 0.0, 50.0, "per-flight zero-rate offset std")
    gyro_bias_walk_deg_s_rts: float = bounded(0.002, 0.0, 1.0)
    acc_bias_std_m_s2: float = bounded(0.05, 0.0, 2.0)
    vibration_acc_std_m_s2: float = bounded(0.05, 0.0, 5.0, "extra accel std at hover thrust")
    vibration_gyro_std_deg_s: float = bounded(0.3, 0.0, 50.0, "extra gyro std at hover thrust")


class ImuNoise:
    """Adds noise to ideal body-frame gyro (rad/s) and accelerometer (m/s^2) readings."""

    def __init__(self, opts: ImuOptions, rng: np.random.Generator, rate_hz: float):
        self.opts = opts
        self.rng = rng
        self.rate_hz = rate_hz
        on = 1.0 if opts.noise else 0.0
        self.gyro_sigma = on * opts.gyro_density_deg_s_rthz * DEG * math.sqrt(rate_hz)
        self.acc_sigma = on * opts.acc_density_ug_rthz * 1e-6 * G * math.sqrt(rate_hz)
        b = rng.standard_normal(6)
        self.gyro_bias = [on * opts.gyro_bias_std_deg_s * DEG * float(x) for x in b[:3]]
        self.acc_bias = [on * opts.acc_bias_std_m_s2 * float(x) for x in b[3:]]
        self._walk = on * opts.gyro_bias_walk_deg_s_rts * DEG / math.sqrt(rate_hz)
        self._vib_acc = on * opts.vibration_acc_std_m_s2
        self._vib_gyro = on * opts.vibration_gyro_std_deg_s * DEG
        self._buf: list[list[float]] = []
        self._i = 0

    def _row(self) -> list[float]:
        if self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((4096, 9)).tolist()
            self._i = 0
        r = self._buf[self._i]
        self._i += 1
        return r

    def apply(
        self, gyro: list[float], acc: list[float], thrust_ratio: float
    ) -> tuple[list[float], list[float]]:
        """``thrust_ratio`` is total thrust / hover thrust (0 with motors off)."""
        o = self.apply6(gyro[0], gyro[1], gyro[2], acc[0], acc[1], acc[2], thrust_ratio)
        return [o[0], o[1], o[2]], [o[3], o[4], o[5]]

    def apply6(
        self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, thrust_ratio: float
    ) -> tuple[float, float, float, float, float, float]:
        """:meth:`apply` on six scalars (gyro rad/s, accelerometer m/s^2): the hot path."""
        if self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((4096, 9)).tolist()
            self._i = 0
        n = self._buf[self._i]
        self._i += 1
        gb, ab, w = self.gyro_bias, self.acc_bias, self._walk
        gb[0] += w * n[6]
        gb[1] += w * n[7]
        gb[2] += w * n[8]
        vr = thrust_ratio if thrust_ratio > 0.0 else 0.0
        sg = math.hypot(self.gyro_sigma, self._vib_gyro * vr)
        sa = math.hypot(self.acc_sigma, self._vib_acc * vr)
        return (
            gx + gb[0] + sg * n[0],
            gy + gb[1] + sg * n[1],
            gz + gb[2] + sg * n[2],
            ax + ab[0] + sa * n[3],
            ay + ab[1] + sa * n[4],
            az + ab[2] + sa * n[5],
        )
