"""From ``control_t`` to the four motor PWM ratios, as the cf2 firmware does it.

Three steps, each one firmware function (``stabilizer.c`` ``controlMotors``):

1. :func:`legacy` (``power_distribution_quadrotor.c`` ``powerDistributionLegacy``): the
   X mixer on the int16 roll/pitch (halved, truncated) and yaw, in int32 "thrust counts";
2. :func:`battery_compensation` (``motorsCompensateBatteryVoltage`` in ``motors.c``, on by
   default for the cf2 with the 2.1+ propellers): the count is read as a thrust (65535 =
   ``THRUST_MAX`` = 0.12 N per motor), the cubic voltage-to-thrust fit is inverted for the
   motor voltage, and the voltage divided by the low-passed battery voltage gives the duty
   ratio; a thrust under ``THRUST_MIN`` (or a battery under 2 V) gives 0;
3. :func:`cap` (``powerDistributionCap``): if a motor asks for more than 65535, all four
   are shifted down by the excess (attitude authority is kept over thrust), and every motor
   is raised to the idle thrust (0 on a cf2 without ``CONFIG_MOTORS_REQUIRE_ARMING``).

:func:`filter_supply_voltage` is the 1 kHz battery low-pass of step 2 (``b = 0.01``, from
4.2 V at boot); the caller keeps its state. :func:`control_motors` runs the three steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nanoflie.firmware.cf2.filters import ZERO, F, cbrtf, sqrtf
from nanoflie.firmware.cf2.guard import to_int
from nanoflie.firmware.cf2.types import Control

UINT16_MAX = 65535
MOTORS_PWM_BITS = 8

# platform_defaults_cf2.h, CONFIG_CRAZYFLIE_21_PLUS (the default propellers)
VMOTOR2THRUST0 = F(-0.02476537915958403)
VMOTOR2THRUST1 = F(0.06523793527519485)
VMOTOR2THRUST2 = F(-0.026792504967750107)
VMOTOR2THRUST3 = F(0.006776789303971145)
THRUST_MIN = F(0.012817578393224994)  # N per motor
THRUST_MAX = F(0.12)  # N per motor
SUPPLY_VOLTAGE_AT_BOOT = F(4.2)
SUPPLY_VOLTAGE_B = F(0.01)

_3, _6 = F(3), F(6)
_P = -VMOTOR2THRUST2 / (_3 * VMOTOR2THRUST3)
_R = VMOTOR2THRUST1 / (_3 * VMOTOR2THRUST3)
# the constant parts of the inversion, rounded as the C evaluates them
_PPP = _P * _P * _P
_V2V1 = VMOTOR2THRUST2 * VMOTOR2THRUST1
_3V3 = _3 * VMOTOR2THRUST3
_Q_DEN = _6 * VMOTOR2THRUST3 * VMOTOR2THRUST3
_RP = _R - _P * _P
_RP3 = _RP * _RP * _RP
_UINT16_MAX_F = F(UINT16_MAX)
_TWO_VOLTS = F(2.0)
_HALF_DIVISOR = F(2.0)

Motors = tuple[int, int, int, int]


@dataclass(frozen=True, slots=True)
class MotorOutputs:
    """One ``controlMotors`` pass: int32 counts before and after the battery compensation
    (``motor.m1req`` ... log the latter), the uint16 PWM ratios, and whether a cap applied."""

    uncapped: Motors
    bat_comp_uncapped: Motors
    pwm: Motors
    is_capped: bool


def legacy(control: Control) -> Motors:
    """``powerDistributionLegacy``: (m1, m2, m3, m4) int32 thrust counts."""
    r = F(to_int(F(control.roll) / _HALF_DIVISOR))  # int16_t r = roll / 2.0f
    p = F(to_int(F(control.pitch) / _HALF_DIVISOR))
    t, y = F(control.thrust), F(control.yaw)
    return (to_int(t - r + p + y), to_int(t - r - p - y), to_int(t + r - p + y),
            to_int(t + r + p - y))


def compensate_battery_voltage(
    thrust_counts: float, supply_voltage: float, enabled: bool = True
) -> np.float32:
    """``motorsCompensateBatteryVoltage``: a thrust count to the duty count (float)."""
    i_thrust = F(thrust_counts)
    if not enabled:
        return i_thrust
    v_supply = F(supply_voltage)
    if v_supply < _TWO_VOLTS:
        return ZERO
    thrust = (i_thrust / _UINT16_MAX_F) * THRUST_MAX
    if thrust < THRUST_MIN:
        return ZERO
    q = _PPP + (_V2V1 - _3V3 * (VMOTOR2THRUST0 - thrust)) / _Q_DEN
    qrp = sqrtf(q * q + _RP3)
    motor_voltage = cbrtf(q + qrp) + cbrtf(q - qrp) + _P
    ratio = motor_voltage / v_supply
    return _UINT16_MAX_F * ratio


def filter_supply_voltage(filtered: float, measured: float) -> np.float32:
    """One 1 kHz step of ``batteryCompensation``'s battery low-pass."""
    v = F(filtered)
    return v + SUPPLY_VOLTAGE_B * (F(measured) - v)


def battery_compensation(uncapped: Motors, supply_voltage: float, enabled: bool = True) -> Motors:
    """``batteryCompensation`` on four counts (float results truncated to int32)."""
    m = [to_int(compensate_battery_voltage(u, supply_voltage, enabled)) for u in uncapped]
    return (m[0], m[1], m[2], m[3])


def idle_thrust(param_value: int = 0, require_arming: bool = False) -> int:
    """``powerDistributionGetIdleThrust``: the ``powerDist.idleThrust`` param, or 0 on a
    build without ``CONFIG_MOTORS_REQUIRE_ARMING`` (the cf2's default)."""
    return int(param_value) if require_arming else 0


def cap(uncapped: Motors, idle: int = 0) -> tuple[Motors, bool]:
    """``powerDistributionCap``: (uint16 PWM ratios, whether the top was capped).

    The C goes through a float in ``capMinThrust``; the counts stay far below 2**24, where
    int and float32 agree, so integer arithmetic gives the same result."""
    highest = max(0, *uncapped)
    reduction = highest - UINT16_MAX if highest > UINT16_MAX else 0
    out = [max(m - reduction, idle) for m in uncapped]
    return (out[0], out[1], out[2], out[3]), reduction > 0


def control_motors(
    control: Control, supply_voltage: float, idle: int = 0, bat_compensated: bool = True
) -> MotorOutputs:
    """``controlMotors`` with the already filtered battery voltage."""
    uncapped = legacy(control)
    compensated = battery_compensation(uncapped, supply_voltage, bat_compensated)
    pwm, capped = cap(compensated, idle)
    return MotorOutputs(uncapped, compensated, pwm, capped)


def pwm_compare(ratio: int) -> int:
    """``motorsConv16ToBits``: the brushed motors' 8-bit timer compare for a ratio."""
    return (int(ratio) >> (16 - MOTORS_PWM_BITS)) & ((1 << MOTORS_PWM_BITS) - 1)
