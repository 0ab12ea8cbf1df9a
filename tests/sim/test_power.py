"""Thrust curve, motor model and battery."""

import numpy as np
import pytest

from nanoflie.sim.options import BatteryOptions, MotorOptions
from nanoflie.sim.power import Battery, motor_thrust_n, ocv, pwm_for_thrust

pytestmark = pytest.mark.unit


def test_thrust_curve_known_answer():
    o = MotorOptions(thrust_scale=1.0)
    v = 4.0 * 40000 / 65535
    expected = -0.014831 + 0.047245 * v - 0.018474 * v**2 + 0.005961 * v**3
    assert motor_thrust_n(40000, 4.0, o) == pytest.approx(expected)
    assert motor_thrust_n(0, 4.0, o) == 0.0


def test_thrust_rises_with_pwm_and_voltage_and_inverts():
    o = MotorOptions()
    pwms = np.linspace(15000, 65535, 30)
    f = [motor_thrust_n(p, 3.8, o) for p in pwms]
    assert np.all(np.diff(f) > 0)
    assert motor_thrust_n(50000, 4.1, o) > motor_thrust_n(50000, 3.6, o)
    target = motor_thrust_n(47000, 3.9, o)
    assert pwm_for_thrust(target, 3.9, o) == pytest.approx(47000, abs=1)


def test_battery_sags_under_load_and_discharges():
    b = Battery(BatteryOptions(), camera_powered=True)
    v0 = b.vbat
    for _ in range(6000):  # 60 s at hover thrust of the thesis vehicle
        b.update([0.0626] * 4, 0.01)
    assert b.vbat < v0 and b.soc < 1.0
    assert 1.0 < b.current_a < 3.0  # a few amps at hover, as a 170 mAh cell lasts ~4 min
    idle = Battery(BatteryOptions(), camera_powered=False)
    idle.update([0.0] * 4, 0.01)
    assert idle.vbat > b.vbat + 0.1
    assert ocv(0.0) < ocv(0.5) < ocv(1.0)
