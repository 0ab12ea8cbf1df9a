"""Mahony sensor fusion: convergence from a tilted start, bias rejection, gyro calibration."""

import math

import numpy as np
import pytest

from nanoflie.firmware.mahony import GyroBiasCalibrator, MahonyFilter

pytestmark = pytest.mark.unit


def q_about_x(angle_rad):
    return (math.cos(angle_rad / 2), math.sin(angle_rad / 2), 0.0, 0.0)


def test_converges_from_a_tilted_start_to_the_gravity_direction():
    f = MahonyFilter()
    f.reset(q_about_x(math.radians(20.0)))  # believes 20 deg roll; the vehicle is level
    dt = 1 / 250
    for _ in range(int(15 / dt)):
        f.update(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, dt)
    roll, pitch, _ = f.euler_rpy_deg()
    assert abs(roll) < 0.5 and abs(pitch) < 0.5
    # and it does move at the rate twoKp sets: after 1 s it is not there yet
    g = MahonyFilter()
    g.reset(q_about_x(math.radians(20.0)))
    for _ in range(250):
        g.update(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, dt)
    assert 1.0 < g.euler_rpy_deg()[0] < 19.0


def test_firmware_euler_convention():
    f = MahonyFilter()
    f.reset(q_about_x(math.radians(10.0)))  # rotation about +x (forward): right side down
    assert f.euler_rpy_deg()[0] > 9.9
    c, s = math.cos(math.radians(5)), math.sin(math.radians(5))
    f.reset((c, 0.0, s, 0.0))  # +10 deg about body y (left): nose down
    assert f.euler_rpy_deg()[1] < -9.9  # the firmware's legacy pitch is +nose up


def test_accelerometer_feedback_rejects_a_gyro_bias():
    f = MahonyFilter()
    dt = 1 / 250
    bias = 1.0  # deg/s on the roll gyro
    for _ in range(int(60 / dt)):
        f.update(bias, 0.0, 0.0, 0.0, 0.0, 1.0, dt)
    roll = f.euler_rpy_deg()[0]
    # proportional feedback alone settles at bias / (twoKp / 2) = 2.5 deg; the integral term
    # then eats into it. Open-loop integration would have drifted 60 deg.
    p_only = math.degrees(math.radians(bias) / (0.8 / 2))
    assert abs(roll) < p_only
    assert abs(f.ifb_x) > 0.0  # the integral term has started to learn the bias


def test_gyro_bias_calibration_at_rest_and_refusal_while_moving():
    rng = np.random.default_rng(1)
    cal = GyroBiasCalibrator()
    true_bias = np.array([3.0, -2.0, 0.5])
    for x in rng.normal(0, 1, (127, 3)) * 0.1:
        assert not cal.add(*(true_bias + x))
    assert cal.add(*(true_bias + rng.normal(0, 0.1, 3)))
    assert np.allclose(cal.bias, true_bias, atol=0.05)
    moving = GyroBiasCalibrator()
    for i in range(500):
        moving.add(30 * math.sin(i * 0.1), 0.0, 0.0)
    assert not moving.calibrated
