"""Aerodynamic effects: rotor drag, ground effect and a seeded disturbance model.

- Rotor drag (Förster 2015): F_B = K * sum(omega) * v_B with K_xy = -9.1785e-7 and
  K_z = -10.311e-7 kg/rad, applied against the air-relative velocity in the body frame.
- Ground effect (Cheeseman and Bennett 1955): T_IGE / T_OGE = 1 / (1 - (R / 4z)^2),
  capped so it stays finite on the floor.
- Disturbances: an Ornstein-Uhlenbeck wind (turbulence, e.g. from the room's air handling and
  the vehicle's own recirculating downwash) plus Poisson gusts, and a small random torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.config import bounded


@dataclass(frozen=True)
class AeroOptions:
    rotor_drag: bool = True
    drag_k_xy: float = 9.1785e-7
    drag_k_z: float = 10.311e-7
    ground_effect: bool = True
    rotor_radius_m: float = bounded(0.0225, 0.001, 0.2)
    ground_effect_max_gain: float = bounded(1.6, 1.0, 3.0)


@dataclass(frozen=True)
class DisturbanceOptions:
    enabled: bool = True
    turbulence_std_m_s: float = bounded(0.12, 0.0, 5.0, "per-axis horizontal wind std")
    turbulence_z_ratio: float = bounded(0.3, 0.0, 2.0, "vertical wind std / horizontal")
    turbulence_tau_s: float = bounded(1.5, 0.01, 60.0, "wind correlation time")
    gust_rate_hz: float = bounded(0.05, 0.0, 10.0)
    gust_speed_m_s: float = bounded(0.6, 0.0, 10.0)
    gust_duration_s: float = bounded(0.8, 0.01, 10.0)
    body_drag_n_per_m_s: float = bounded(0.004, 0.0, 1.0, "linear airframe drag")
    torque_std_nm: float = bounded(2.0e-6, 0.0, 1e-3, "random torque from recirculation")
    torque_tau_s: float = bounded(0.2, 0.01, 10.0)


def ground_effect_gain(height_m: float, opts: AeroOptions) -> float:
    if not opts.ground_effect or height_m <= 0.0:
        return opts.ground_effect_max_gain if opts.ground_effect else 1.0
    ratio = opts.rotor_radius_m / (4.0 * height_m)
    denom = 1.0 - ratio * ratio
    if denom <= 1.0 / opts.ground_effect_max_gain:
        return opts.ground_effect_max_gain
    return 1.0 / denom


class Disturbance:
    """Wind velocity (world frame) and a body torque, updated at a fixed step."""

    def __init__(self, opts: DisturbanceOptions, rng: np.random.Generator, dt: float):
        self.opts = opts
        self.rng = rng
        self.dt = dt
        self.wind = [0.0, 0.0, 0.0]
        self.torque = [0.0, 0.0, 0.0]
        self._gust = [0.0, 0.0, 0.0]
        self._gust_left = 0.0
        a = math.exp(-dt / opts.turbulence_tau_s)
        self._a = a
        self._b = math.sqrt(1.0 - a * a)
        at = math.exp(-dt / opts.torque_tau_s)
        self._at = at
        self._bt = math.sqrt(1.0 - at * at)
        self._buf = np.empty((0, 7))
        self._i = 0

    def _draw(self) -> list[float]:
        if self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((4096, 7))
            self._i = 0
        row = self._buf[self._i].tolist()
        self._i += 1
        return row

    def step(self) -> None:
        o = self.opts
        if not o.enabled:
            return
        n = self._draw()
        s = o.turbulence_std_m_s
        sz = s * o.turbulence_z_ratio
        a, b = self._a, self._b
        self.wind[0] = a * self.wind[0] + b * s * n[0]
        self.wind[1] = a * self.wind[1] + b * s * n[1]
        self.wind[2] = a * self.wind[2] + b * sz * n[2]
        at, bt, ts = self._at, self._bt, o.torque_std_nm
        self.torque[0] = at * self.torque[0] + bt * ts * n[3]
        self.torque[1] = at * self.torque[1] + bt * ts * n[4]
        self.torque[2] = at * self.torque[2] + bt * ts * 0.3 * n[5]
        if self._gust_left > 0.0:
            self._gust_left -= self.dt
            if self._gust_left <= 0.0:
                self._gust = [0.0, 0.0, 0.0]
        elif o.gust_rate_hz > 0.0 and self.rng.random() < o.gust_rate_hz * self.dt:
            heading = self.rng.uniform(0.0, 2.0 * math.pi)
            speed = o.gust_speed_m_s * (0.5 + self.rng.random())
            self._gust = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
            self._gust_left = o.gust_duration_s

    def wind_velocity(self) -> tuple[float, float, float]:
        g = self._gust
        w = self.wind
        return (w[0] + g[0], w[1] + g[1], w[2] + g[2])
