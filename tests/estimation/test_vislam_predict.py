"""Lag compensation of the VI-SLAM flight source on a synthetic trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.geometry.rotation import quat_to_R
from nanoflie.estimation.vislam.predict import (
    AccelBuffer,
    ImuVelocityFilter,
    PosePredictor,
    propagate,
)

pytestmark = pytest.mark.unit

W = 2.0 * np.pi * 0.7  # a 0.7 Hz swing in x and y, like a hover limit cycle
AMP = np.array([0.3, 0.2, 0.05])


def pos(t):
    return AMP * np.sin(W * t + np.array([0.0, 0.5, 1.0]))


def vel(t):
    return AMP * W * np.cos(W * t + np.array([0.0, 0.5, 1.0]))


def acc(t):
    return -AMP * W * W * np.sin(W * t + np.array([0.0, 0.5, 1.0]))


def tilt(t):
    """A body that leans and turns, to check the rotation of the specific force."""
    return Rotation.from_euler("xyz", [0.2 * np.sin(3 * t), -0.15 * np.cos(2 * t), 0.4 * t])


def specific_force_B(t):
    """What the accelerometer reads: R^T (a + g z)."""
    return tilt(t).as_matrix().T @ (acc(t) + np.array([0.0, 0.0, GRAVITY_M_S2]))


def feed_imu(pred: PosePredictor, t0: float, t1: float, hz: float = 100.0) -> None:
    """IMU samples on the 1 / hz grid in [t0, t1] (the predictor keeps the last 2 s)."""
    k0, k1 = int(np.ceil(t0 * hz - 1e-9)), int(np.floor(t1 * hz + 1e-9))
    for t in np.arange(k0, k1 + 1) / hz:
        x, y, z, w = tilt(t).as_quat()
        pred.on_imu(t, specific_force_B(t), quat_to_R(np.array([w, x, y, z])))


def test_quat_to_R_matches_scipy():
    q = Rotation.from_euler("xyz", [0.3, -0.2, 1.1])
    x, y, z, w = q.as_quat()
    assert np.allclose(quat_to_R(np.array([w, x, y, z])), q.as_matrix(), atol=1e-12)


def test_propagate_constant_acceleration_is_exact():
    a = np.array([1.0, -2.0, 0.5])
    segs = [(0.01, a)] * 10
    p, v = propagate(np.zeros(3), np.array([0.1, 0.0, 0.0]), segs, t_cv=0.2)
    p_end = np.array([0.1, 0, 0]) * 0.1 + 0.5 * a * 0.1**2
    v_end = np.array([0.1, 0, 0]) + a * 0.1
    assert np.allclose(v, v_end)
    assert np.allclose(p, p_end + v_end * 0.2)


def test_accel_buffer_segments_cover_the_span():
    buf = AccelBuffer()
    for k in range(10):
        buf.add(0.01 * k, np.full(3, float(k)))
    segs = buf.segments(0.015, 0.05)
    assert sum(dt for dt, _ in segs) == pytest.approx(0.035)
    assert segs[0][1][0] == 1.0 and segs[0][0] == pytest.approx(0.005)
    # past the newest sample the pieces stop there (the caller goes on at constant velocity)
    assert sum(dt for dt, _ in buf.segments(0.05, 0.5)) == pytest.approx(0.04)
    assert buf.segments(0.2, 0.3) == []


@pytest.mark.parametrize("mode", ["velocity", "imu"])
def test_prediction_beats_the_stale_pose(mode):
    """Capture at t_c, delivery 40 ms later, lead 0.24 s: the pose is 0.28 s old at the target."""
    pred = PosePredictor(mode, "slam", max_age_s=0.2)
    t_c, t_now, lead = 5.0, 5.04, 0.24
    feed_imu(pred, 4.5, t_now - 0.012)  # the newest IMU sample is 12 ms old on arrival
    pred.on_pose(t_c, pos(t_c), vel(t_c))
    p = pred.predict(t_now + lead, t_now)
    truth = pos(t_now + lead)
    stale = np.linalg.norm(pos(t_c) - truth)
    err = np.linalg.norm(p - truth)
    assert err < 0.5 * stale
    # exact within the part the IMU covers: compare with the closed form for a 40 ms span
    if mode == "imu":
        p_imu = pred.predict(t_now - 0.012, t_now)
        assert np.linalg.norm(p_imu - pos(t_now - 0.012)) < 2e-4


def test_imu_prediction_follows_a_turn_better_than_constant_velocity():
    errs = {}
    for mode in ("velocity", "imu"):
        pred = PosePredictor(mode, "slam", max_age_s=0.2)
        e = []
        for t_c in np.arange(1.0, 8.0, 0.04):
            t_now = t_c + 0.04
            feed_imu(pred, t_c - 0.04, t_now)  # every sample up to t_now has arrived
            pred.on_pose(t_c, pos(t_c), vel(t_c))
            e.append(np.linalg.norm(pred.predict(t_now, t_now) - pos(t_now)))
        errs[mode] = np.sqrt(np.mean(np.square(e)))
    assert errs["imu"] < 0.05 * errs["velocity"]


def test_no_prediction_from_an_old_or_lost_pose():
    pred = PosePredictor("imu", "slam", max_age_s=0.2)
    assert pred.predict(1.0, 1.0) is None
    pred.on_pose(1.0, np.zeros(3), np.zeros(3))
    assert pred.predict(1.25, 1.05) is not None
    assert pred.predict(1.5, 1.25) is None
    pred.on_pose(1.3, np.zeros(3), np.zeros(3))
    pred.reset()
    assert pred.predict(1.35, 1.35) is None


def test_filter_velocity_is_cleaner_than_frame_differences():
    """Noisy 25 Hz positions + 100 Hz IMU: the filter's velocity beats the differences."""
    rng = np.random.default_rng(3)
    pred = PosePredictor("imu", "filter", max_age_s=0.2, accel_sigma=1.0, meas_sigma=0.005)
    e_f, e_d = [], []
    p_prev, v_ema = None, np.zeros(3)
    for t_c in np.arange(1.0, 11.0, 0.04):
        feed_imu(pred, t_c - 0.04, t_c)
        z = pos(t_c) + rng.normal(0.0, 0.005, 3)
        if p_prev is not None:
            v_ema = 0.5 * v_ema + 0.5 * (z - p_prev) / 0.04  # as the SLAM's own estimate
        p_prev = z
        pred.on_pose(t_c, z, v_ema)
        if t_c > 3.0:
            e_f.append(pred.v - vel(t_c))
            e_d.append(v_ema - vel(t_c))
    rms_f = np.sqrt(np.mean(np.square(e_f)))
    rms_d = np.sqrt(np.mean(np.square(e_d)))
    assert rms_f < 0.3 * rms_d


def test_filter_keeps_its_velocity_over_a_jump_and_restarts_after_a_gap():
    f = ImuVelocityFilter(accel_sigma=1.0, meas_sigma=0.01, gate_m=0.3, max_gap_s=0.5)
    buf = AccelBuffer()
    for k in range(200):
        buf.add(0.01 * k, np.array([1.0, 0.0, 0.0]) if k < 50 else np.zeros(3))
    f.update(0.0, np.zeros(3), np.zeros(3), buf.segments)
    for t in np.arange(0.04, 0.5, 0.04):  # positions of a 1 m/s^2 start, velocity from the IMU
        v = f.update(t, np.array([0.5 * t * t, 0.0, 0.0]), np.zeros(3), buf.segments)
    assert v[0] == pytest.approx(0.48, abs=0.02)
    # a 1 m jump (say a relocalisation): the position is taken, the velocity is kept
    v = f.update(0.52, np.array([1.5, 0.0, 0.0]), np.zeros(3), buf.segments)
    assert f.rebases == 1 and f.x[0] == 1.5 and v[0] == pytest.approx(0.5, abs=0.02)
    v = f.update(0.56, np.array([1.52, 0.0, 0.0]), np.zeros(3), buf.segments, rebase=True)
    assert f.rebases == 2 and v[0] == pytest.approx(0.5, abs=0.02)
    # after a gap longer than max_gap_s it starts again from the velocity it is given
    v = f.update(1.2, np.array([1.9, 0.0, 0.0]), np.array([0.1, 0.0, 0.0]), buf.segments)
    assert f.starts == 2 and v[0] == pytest.approx(0.1)


def test_predictor_rebases_after_a_reset():
    pred = PosePredictor("imu", "filter", max_age_s=0.2)
    feed_imu(pred, 0.0, 2.0)
    for t_c in np.arange(1.0, 1.8, 0.04):
        pred.on_pose(t_c, pos(t_c), vel(t_c))
    v_before = pred.v.copy()
    pred.reset()  # the SLAM relocalised: its own velocity restarts from zero
    assert pred.predict(1.82, 1.82) is None
    pred.on_pose(1.8, pos(1.8), np.zeros(3))
    assert pred.filter.rebases == 1
    assert np.linalg.norm(pred.v - vel(1.8)) < 0.2 * np.linalg.norm(v_before)
