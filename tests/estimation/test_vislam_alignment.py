"""Attitude interpolation, barometric scale (eq. 6.12), the frame timestamp filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nanoflie.core.geometry.camera_models import pal_fisheye_default
from nanoflie.core.messages import CameraFrame
from nanoflie.estimation.vislam.alignment import AttitudeBuffer, BaroBuffer, map_scale
from nanoflie.estimation.vislam.manager import VisualInertialSlam
from nanoflie.estimation.vislam.options import ScaleOptions, SlamOptions

pytestmark = pytest.mark.unit


def _qz(deg: float) -> np.ndarray:
    a = math.radians(deg) / 2.0
    return np.array([math.cos(a), 0.0, 0.0, math.sin(a)])


def test_attitude_is_interpolated_to_the_frame_time() -> None:
    buf = AttitudeBuffer(max_extrapolation_s=0.05)
    buf.add(0.0, _qz(0.0))
    buf.add(0.01, _qz(10.0))
    q = buf.at(0.0075)
    assert q is not None
    np.testing.assert_allclose(q, _qz(7.5), atol=1e-12)
    assert buf.at(0.05) is not None and buf.at(0.07) is None and buf.at(-0.06) is None
    buf.add(0.02, -_qz(20.0))  # the same rotation, other hemisphere
    np.testing.assert_allclose(abs(buf.at(0.015) @ _qz(15.0)), 1.0, atol=1e-12)


def test_baro_scale_uses_the_vertical_baseline_and_falls_back() -> None:
    opts = ScaleOptions(method="baro", baseline_m=0.8)
    up = map_scale(opts, np.array([0.0, 0.0, 1.0]), np.array([2.0]), 0.9)
    assert up.method == "baro" and up.scale == pytest.approx(0.9)
    tilted = np.array([math.sin(0.5), 0.0, math.cos(0.5)])
    assert map_scale(opts, tilted, np.array([2.0]), 0.9).scale == pytest.approx(
        0.9 / math.cos(0.5))
    flat = map_scale(opts, np.array([1.0, 0.0, 0.0]), np.array([2.0]), 0.9)
    assert flat.method == "fixed_baseline" and flat.scale == pytest.approx(0.8)
    assert map_scale(opts, np.array([0.0, 0.0, 1.0]), np.array([2.0]), None).scale == 0.8
    depth = map_scale(ScaleOptions(method="scene_depth", scene_depth_m=3.0),
                      np.array([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 10.0]), None)
    assert depth.scale == pytest.approx(1.5)


def test_reference_barometer_cancels_the_weather() -> None:
    buf = BaroBuffer()
    for k in range(100):
        t = 0.01 * k
        weather = 3.0 * t  # the air pressure drifts: every barometer reads it
        buf.add(t, 10.0 + weather + (1.0 if t >= 0.5 else 0.0))
        buf.add(t, 9.0 + weather, reference=True)
    assert buf.altitude(0.45, 0.2) == pytest.approx(1.0)
    assert buf.altitude(0.99, 0.2) == pytest.approx(2.0)


def test_timestamp_filter_removes_the_capture_lag_jitter() -> None:
    rng = np.random.default_rng(0)
    slam = VisualInertialSlam(pal_fisheye_default(), SlamOptions(), rng)
    raw = VisualInertialSlam(pal_fisheye_default(), SlamOptions(frame_period_s=0.0), rng)
    img = np.zeros((4, 4), np.uint8)
    err_f, err_r = [], []
    for k in range(300):
        t_capture = 7.0 + 0.04 * k
        lag = max(0.001, rng.normal(0.021, 0.011))
        frame = CameraFrame(t_capture, t_capture + lag, img, True, seq=k)
        err_f.append(slam.frame_time(frame) - t_capture)
        err_r.append(raw.frame_time(frame) - t_capture)
    assert np.std(err_r[50:]) > 0.008
    assert np.std(err_f[50:]) < 0.003 and abs(np.mean(err_f[50:])) < 0.003
