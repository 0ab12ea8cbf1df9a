"""Rotor thrust from PWM and battery voltage, first-order motor lag, and the battery.

Thrust curve: the per-motor static thrust as a cubic in the motor voltage
v = vbat * PWM / 65535. Each vehicle model has its own calibration (``MotorOptions.curve``,
docs/facts.md "Thrust, motors and battery"):

- ``crazyflie1_camera`` (curve ``cubic``): Bitcraze's legacy-prop fit times ``thrust_scale``.
  The thesis vehicle (CF1, 7 mm motors, 25.5 g with the camera) hovers at about 90 % throttle
  with the payload and 95 % with the camera powered (fig. 7.2): ``thrust_scale`` is fixed so
  that the default ``crazyflie1_camera`` reproduces that (docs/calibration.md).
- ``crazyflie21`` (curve ``foerster2015``): Förster's per-motor fit in PWM,
  F = 2.130295e-11 PWM^2 + 1.032633e-6 PWM + 5.48456e-4 N, taken to hold at the battery
  voltage ``foerster_vref_v`` and rewritten as a curve in v, so that thrust still follows the
  battery. A 29 g CF2.1 then hovers near 37,000 PWM (56 %).

:func:`resolve_motors` turns ``curve`` into the concrete cubic the airframe runs.

Battery: a 1-cell LiPo with an open-circuit voltage curve over the state of charge and an
internal resistance. Motor electrical power follows momentum theory, P = c F^1.5 per rotor,
plus the electronics and, when powered, the camera and transmitter.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from nanoflie.sim.options import BatteryOptions, MotorOptions

PWM_FULL = 65535.0

FOERSTER_PWM_POLY: tuple[float, float, float] = (5.48456e-4, 1.032633e-6, 2.130295e-11)
"""Förster 2015, per-motor static thrust in N: c0 + c1 PWM + c2 PWM^2 (PWM 0..65535)."""

VEHICLE_CURVES: dict[str, str] = {"crazyflie1_camera": "cubic", "crazyflie21": "foerster2015"}
"""The calibration each vehicle model flies with when ``MotorOptions.curve`` is ``vehicle``."""




def foerster_poly(vref_v: float) -> tuple[float, float, float, float]:
    """Förster's PWM fit as a cubic in v = vbat PWM / 65535 that matches it at ``vref_v``."""
    c0, c1, c2 = FOERSTER_PWM_POLY
    k = PWM_FULL / vref_v  # PWM per volt at the reference battery voltage
    return (c0, c1 * k, c2 * k * k, 0.0)


def resolve_motors(opts: MotorOptions, model: str) -> MotorOptions:
    """``opts`` with the curve made concrete for vehicle ``model``: a ``cubic`` curve.

    ``cubic`` (also ``vehicle`` on the thesis vehicle) comes back unchanged, the very same
    object; ``foerster2015`` comes back as :func:`foerster_poly` with ``thrust_scale`` 1.
    """
    curve = VEHICLE_CURVES.get(model, "cubic") if opts.curve == "vehicle" else opts.curve
    if curve == "cubic":
        return opts
    return replace(
        opts, curve="cubic", thrust_poly=foerster_poly(opts.foerster_vref_v), thrust_scale=1.0
    )


def motor_thrust_n(pwm: float, vbat: float, opts: MotorOptions) -> float:
    """Static thrust of one rotor in newtons (never negative).

    Pass ``resolve_motors(opts, model)``: a ``vehicle`` curve reads as ``cubic`` here.
    """
    if pwm <= 0.0:
        return 0.0
    if opts.curve == "foerster2015":
        opts = resolve_motors(opts, "")
    v = vbat * pwm / PWM_FULL
    c0, c1, c2, c3 = opts.thrust_poly
    f = c0 + v * (c1 + v * (c2 + v * c3))
    return f * opts.thrust_scale if f > 0.0 else 0.0


def pwm_for_thrust(thrust_n: float, vbat: float, opts: MotorOptions) -> float:
    """Inverse of :func:`motor_thrust_n` by bisection (for trims and tests)."""
    lo, hi = 0.0, PWM_FULL
    if motor_thrust_n(hi, vbat, opts) < thrust_n:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if motor_thrust_n(mid, vbat, opts) < thrust_n:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def lag_alpha(dt: float, opts: MotorOptions) -> float:
    """Exact discretisation of the first-order lag over one step."""
    return 1.0 - math.exp(-dt / opts.time_constant_s) if opts.lag else 1.0


# LiPo open-circuit voltage against state of charge (typical 1S curve).
_OCV_SOC = (0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00)
_OCV_V = (3.27, 3.50, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.89, 3.96, 4.06, 4.18)




def ocv(soc: float) -> float:
    """Open-circuit voltage by linear interpolation."""
    if soc <= 0.0:
        return _OCV_V[0]
    if soc >= 1.0:
        return _OCV_V[-1]
    for i in range(1, len(_OCV_SOC)):
        if soc <= _OCV_SOC[i]:
            s0, s1 = _OCV_SOC[i - 1], _OCV_SOC[i]
            v0, v1 = _OCV_V[i - 1], _OCV_V[i]
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return _OCV_V[-1]


class Battery:
    """The cell; its state (charge, loaded voltage, current) lives in the float array ``s``
    (layout ``B_*`` of :mod:`nanoflie.sim.airframe_kernels`), which a compiled loop steps in
    place."""

    def __init__(self, opts: BatteryOptions, camera_powered: bool):
        self.opts = opts
        self.camera_powered = camera_powered
        self.s = np.zeros(3)
        self.soc = opts.initial_soc
        self.current_a = opts.electronics_current_a
        self.vbat = ocv(self.soc) - opts.internal_resistance_ohm * self.current_a

    soc = property(lambda self: float(self.s[0]), lambda self, x: self.s.__setitem__(0, x))
    vbat = property(lambda self: float(self.s[1]), lambda self, x: self.s.__setitem__(1, x))
    current_a = property(lambda self: float(self.s[2]), lambda self, x: self.s.__setitem__(2, x))

    def update(self, rotor_thrusts_n: tuple[float, ...] | list[float], dt: float) -> float:
        """Advance by ``dt`` with the present rotor thrusts; returns the loaded voltage."""
        o = self.opts
        p_motors = 0.0
        for f in rotor_thrusts_n:
            if f > 0.0:
                p_motors += o.motor_power_coeff * f * math.sqrt(f)
        v_prev = max(self.vbat, 2.5)
        current = o.electronics_current_a + p_motors / v_prev
        if self.camera_powered:
            current += o.camera_current_a
        self.current_a = current
        if o.discharge:
            self.soc = max(0.0, self.soc - current * dt / (o.capacity_mah * 3.6))
        self.vbat = ocv(self.soc) - o.internal_resistance_ohm * current
        return self.vbat

    @property
    def state(self) -> int:
        """pm.state as the firmware reports it: 0 battery, 3 low power (2014 numbering)."""
        return 3 if self.vbat < self.opts.low_v else 0

    @property
    def level_pct(self) -> int:
        return int(round(100.0 * self.soc))
