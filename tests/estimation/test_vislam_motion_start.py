"""The start in motion (vislam/motion_start.py): gyro bias from the tracked rotations, gravity,
scale and accelerometer bias from the visual-inertial alignment, the images' relative pose.

A synthetic flight with known answers: a body moving and turning smoothly (up to 1.5 m/s^2 and
60 deg/s), a 200 Hz IMU with a gyro and an accelerometer bias, and nodes every 0.1 s as a
monocular SLAM would give them: in a frame S tilted against gravity and at an unknown scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.estimation.vislam.gyro_attitude import GyroAttitude
from nanoflie.estimation.vislam.inertial import AlignNode, ImuBuffer, so3_exp
from nanoflie.estimation.vislam.motion_start import (
    align_with_gravity,
    derotated_parallax_deg,
    gravity_rotation,
    gyro_bias_from_rotations,
    relative_pose_5pt,
    so3_log,
    tilt_from_accelerometer,
)

pytestmark = pytest.mark.unit

G_W = np.array([0.0, 0.0, -GRAVITY_M_S2])
BIAS_G = np.array([-0.003, 0.021, 0.079])  # EuRoC MH_01's gyro bias (rad/s)
BIAS_A = np.array([0.05, -0.08, 0.1])
P_CINB = np.array([0.02, -0.06, 0.01])


def _R(t: float) -> np.ndarray:
    return so3_exp(np.array([0.3 * math.sin(1.1 * t), 0.25 * math.sin(0.7 * t + 0.3),
                             0.9 * t]))


def _p(t: float) -> np.ndarray:
    return np.array([0.6 * math.sin(1.4 * t), 0.5 * math.cos(1.3 * t), 0.2 * math.sin(2.0 * t)])


def _acc(t: float) -> np.ndarray:
    return np.array([-0.6 * 1.4**2 * math.sin(1.4 * t), -0.5 * 1.3**2 * math.cos(1.3 * t),
                     -0.2 * 4.0 * math.sin(2.0 * t)])


def _omega_B(t: float, h: float = 1e-5) -> np.ndarray:
    return so3_log(_R(t - h).T @ _R(t + h)) / (2 * h)


def _flight(duration_s: float = 2.5, rate_hz: float = 200.0):
    """(ImuBuffer, nodes in S, R_WtoS, scale s: metric = s * map units)."""
    buf = ImuBuffer()
    for t in np.arange(0.0, duration_s + 0.1, 1.0 / rate_hz):
        R = _R(t)
        buf.add(float(t), _omega_B(t) + BIAS_G, R.T @ (_acc(t) - G_W) + BIAS_A)
    R_WtoS = so3_exp(np.radians([7.0, -5.0, 30.0]))  # S tilted: a level start in motion
    s = 0.137
    nodes = []
    for t in np.arange(0.05, duration_s, 0.1):
        R = _R(t)
        p_C = _p(t) + R @ P_CINB
        nodes.append(AlignNode(float(t), R_WtoS @ R, R_WtoS @ p_C / s))
    return buf, nodes, R_WtoS, s


def test_so3_log_inverts_so3_exp() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.0) / np.linalg.norm(w)
        assert np.allclose(so3_log(so3_exp(w)), w, atol=1e-6)


def test_gyro_bias_from_the_tracked_rotations() -> None:
    buf, nodes, _, _ = _flight()
    fit = gyro_bias_from_rotations(nodes, buf, np.zeros(3))
    assert np.allclose(fit.bias, BIAS_G, atol=2e-4)
    assert fit.rms_deg < 0.01 < fit.rms0_deg


def test_alignment_finds_gravity_scale_and_accelerometer_bias() -> None:
    buf, nodes, R_WtoS, s = _flight()
    res = align_with_gravity(nodes, buf, P_CINB, BIAS_G)
    assert res.ok, res.reason
    assert res.scale == pytest.approx(s, rel=0.01)
    g_true = R_WtoS @ G_W
    err = math.degrees(math.acos(res.gravity_S @ g_true / np.linalg.norm(res.gravity_S)
                                 / GRAVITY_M_S2))
    assert err < 0.3
    assert np.linalg.norm(res.acc_bias - BIAS_A) < 0.05
    # turned by gravity_rotation, S is gravity aligned
    assert np.allclose(gravity_rotation(res.gravity_S) @ g_true / GRAVITY_M_S2, [0, 0, -1],
                       atol=0.01)


def test_alignment_with_a_wrong_gyro_bias_is_worse() -> None:
    """The bias matters: left in, it turns gravity into the velocity rows."""
    buf, nodes, R_WtoS, s = _flight()
    good = align_with_gravity(nodes, buf, P_CINB, BIAS_G)
    bad = align_with_gravity(nodes, buf, P_CINB, np.zeros(3))
    assert abs(bad.scale / s - 1) > 3 * abs(good.scale / s - 1)


def test_a_camera_without_motion_gives_no_scale() -> None:
    buf = ImuBuffer()
    for t in np.arange(0.0, 2.6, 0.005):
        buf.add(float(t), BIAS_G, -G_W + BIAS_A)
    nodes = [AlignNode(float(t), np.eye(3), np.zeros(3)) for t in np.arange(0.05, 2.5, 0.1)]
    res = align_with_gravity(nodes, buf, np.zeros(3), BIAS_G)
    assert not res.ok


def test_tilt_from_accelerometer_puts_the_specific_force_up() -> None:
    R = so3_exp(np.radians([20.0, -10.0, 0.0]))
    f_B = R.T @ np.array([0.0, 0.0, GRAVITY_M_S2])
    R_est = tilt_from_accelerometer(f_B)
    assert np.allclose(R_est @ f_B / GRAVITY_M_S2, [0.0, 0.0, 1.0], atol=1e-9)


def test_gyro_attitude_chains_the_gyro_from_its_reference() -> None:
    buf, _, _, _ = _flight()
    att = GyroAttitude(buf)
    att.bias = BIAS_G
    att.seat(0.5, _R(0.5))
    for t in (0.45, 0.55, 1.0):
        assert math.degrees(np.linalg.norm(so3_log(att.at(t).T @ _R(t)))) < 0.01
    assert att.at(10.0) is None  # beyond the IMU


def test_five_point_relative_pose_recovers_rotation_and_direction() -> None:
    rng = np.random.default_rng(3)
    X = rng.uniform([-2, -1.5, 2], [2, 1.5, 6], size=(150, 3))  # points in camera 0
    R_C1toC0 = so3_exp(np.radians([2.0, -8.0, 3.0]))
    c1 = np.array([0.3, 0.05, 0.1])
    b0 = X / np.linalg.norm(X, axis=1, keepdims=True)
    x1 = (X - c1) @ R_C1toC0  # in camera 1
    b1 = x1 / np.linalg.norm(x1, axis=1, keepdims=True)
    b1[:15] = np.roll(b1[:15], 3, axis=0)  # outliers: mismatched bearings
    rel = relative_pose_5pt(b0, b1, 1e-6, rng)
    assert rel is not None
    assert math.degrees(np.linalg.norm(so3_log(rel.R_C1toC0.T @ R_C1toC0))) < 0.05
    assert rel.t_C1inC0 @ (c1 / np.linalg.norm(c1)) > 0.9999
    assert not rel.inlier_mask[:15].any() and rel.inlier_mask[15:].mean() > 0.95
    assert derotated_parallax_deg(b0[15:], b1[15:], rel.R_C1toC0) > 1.0
    assert derotated_parallax_deg(b0, b0 @ R_C1toC0, R_C1toC0) < 1e-6
