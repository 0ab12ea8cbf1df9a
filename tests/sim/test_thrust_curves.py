"""Each vehicle model flies its own thrust calibration (nanoflie.sim.power.resolve_motors)."""

import pytest

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.models.specs import MOTOR_SPIN, vehicle_spec, yaw_gear
from nanoflie.sim.airframe import YAW_SIGN
from nanoflie.sim.options import MotorOptions
from nanoflie.sim.power import FOERSTER_PWM_POLY, motor_thrust_n, pwm_for_thrust, resolve_motors

pytestmark = pytest.mark.unit


def _foerster(pwm: float) -> float:
    c0, c1, c2 = FOERSTER_PWM_POLY
    return c0 + c1 * pwm + c2 * pwm * pwm


def test_thesis_vehicle_keeps_its_options_object():
    o = MotorOptions()
    assert resolve_motors(o, "crazyflie1_camera") is o
    assert resolve_motors(MotorOptions(curve="cubic"), "crazyflie21").thrust_scale == 0.42


def test_cf2_curve_is_foersters_fit_at_the_reference_voltage():
    o = resolve_motors(MotorOptions(), "crazyflie21")
    assert o.curve == "cubic" and o.thrust_scale == 1.0
    vref = MotorOptions().foerster_vref_v
    for pwm in (10000, 36000, 65535):
        assert motor_thrust_n(pwm, vref, o) == pytest.approx(_foerster(pwm), rel=1e-12)
    assert motor_thrust_n(36000, vref - 0.3, o) < _foerster(36000)  # thrust follows the battery
    # An explicit curve needs no model.
    explicit = MotorOptions(curve="foerster2015")
    assert motor_thrust_n(36000, vref, explicit) == pytest.approx(_foerster(36000))


def test_cf2_hovers_near_36000_pwm_and_the_cf1_near_full_throttle():
    cf2 = vehicle_spec("crazyflie21")
    o = resolve_motors(MotorOptions(), "crazyflie21")
    vref = MotorOptions().foerster_vref_v
    pwm = pwm_for_thrust(cf2.mass_kg * GRAVITY_M_S2 / 4, vref, o)
    assert 0.50 < pwm / 65535 < 0.60  # Förster 2015: 27-29 g hover near 36,000 PWM
    cf1 = vehicle_spec("crazyflie1_camera")
    o1 = resolve_motors(MotorOptions(), "crazyflie1_camera")
    assert pwm_for_thrust(cf1.mass_kg * GRAVITY_M_S2 / 4, 3.9, o1) / 65535 > 0.75


def test_yaw_gear_of_the_model_matches_the_airframe():
    k = MotorOptions().torque_per_thrust_m
    assert yaw_gear() == tuple(s * k for s in YAW_SIGN)
    assert all(g * s < 0 for g, s in zip(yaw_gear(), MOTOR_SPIN, strict=True))
