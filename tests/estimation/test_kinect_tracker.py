"""Kinect tracker on synthetic depth images with known blobs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.core.config import from_dict
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1
from nanoflie.core.messages import Attitude, DepthFrame
from nanoflie.estimation.kinect.background import BackgroundModel
from nanoflie.estimation.kinect.calibration import CalibrationError, estimate_extrinsic
from nanoflie.estimation.kinect.detector import Detector
from nanoflie.estimation.kinect.filter import PositionFilter
from nanoflie.estimation.kinect.options import (
    BackgroundOptions,
    DetectorOptions,
    FilterOptions,
    KinectTrackerOptions,
)
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.sim.sensors.kinect_noise import apply_kinect_noise

pytestmark = pytest.mark.unit

K = KINECT_V1
H, W = K.height, K.width
VV, UU = np.mgrid[0:H, 0:W].astype(np.float64)
RAYS = np.stack([(UU - K.cx) / K.fx, (VV - K.cy) / K.fy, np.ones_like(UU)], axis=-1)


def floor(z: float = 2.5) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def with_disk(z: np.ndarray, p_K: np.ndarray, r: float) -> np.ndarray:
    """A fronto-parallel disk of radius r (m) centred at p_K."""
    out = z.copy()
    u, v, zc = K.project(p_K)
    out[(UU - u) ** 2 + (VV - v) ** 2 <= (r * K.fx / zc) ** 2] = zc
    return out


def with_sphere(z: np.ndarray, c_K: np.ndarray, r: float) -> np.ndarray:
    """Ray-traced sphere: planar depth of the front surface."""
    d = RAYS / np.linalg.norm(RAYS, axis=-1, keepdims=True)
    b = d @ c_K
    disc = b**2 - (c_K @ c_K - r**2)
    hit = disc >= 0
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    out = z.copy()
    out[hit] = (t * d[..., 2])[hit]
    return out


def background(rng: np.random.Generator, bg: np.ndarray, n: int = 8) -> np.ndarray:
    model = BackgroundModel(BackgroundOptions(n_frames=n))
    for _ in range(n):
        model.add(apply_kinect_noise(bg, rng))
    assert model.ready
    return model.background


@pytest.mark.parametrize("downsample", [1, 2])
@pytest.mark.parametrize("p_K", [(0.0, 0.0, 2.0), (0.4, -0.3, 2.0), (-0.6, 0.5, 1.6)])
def test_disk_detected_within_1cm(downsample: int, p_K: tuple) -> None:
    rng = np.random.default_rng(10)
    B = background(rng, floor())
    p = np.array(p_K)
    det = Detector(DetectorOptions(downsample=downsample))
    for _ in range(5):
        res = det.detect(apply_kinect_noise(with_disk(floor(), p, 0.04), rng), B)
        assert res.chosen is not None and len(res.detections) == 1
        assert np.linalg.norm(res.chosen.p_K - p) < 0.01
        assert res.chosen.radius_m == pytest.approx(0.04, rel=0.25)
        assert res.chosen.background_distance_m == pytest.approx(2.5 - p[2], abs=0.03)


def test_sphere_centre_with_surface_offset() -> None:
    rng = np.random.default_rng(11)
    B = background(rng, floor())
    c = np.array([0.2, 0.1, 2.0])
    det = Detector(DetectorOptions(surface_to_centre_m=0.04))
    raw = Detector()
    z = apply_kinect_noise(with_sphere(floor(), c, 0.04), rng)
    assert np.linalg.norm(det.detect(z, B).chosen.p_K - c) < 0.01
    assert np.linalg.norm(raw.detect(z, B).chosen.p_K - c) > 0.03  # the surface, not the centre


def test_invalid_pixels() -> None:
    rng = np.random.default_rng(12)
    bg = floor()
    bg[:, :200] = np.nan  # no return: the background there reads as far
    bg[:100, 400:] = np.inf
    bg[380:, 400:] = 0.0
    B = background(rng, bg)
    assert np.isfinite(B).all() and B[240, 100] == pytest.approx(10.0)
    det = Detector()
    # in front of an invalid background region: found
    p = np.array([-0.7, 0.0, 2.0])
    res = det.detect(apply_kinect_noise(with_disk(bg, p, 0.04), rng), B)
    assert res.chosen is not None and np.linalg.norm(res.chosen.p_K - p) < 0.01
    # invalid pixels in the image are never foreground
    for bad in (np.nan, np.inf, 0.0, -1.0):
        z = apply_kinect_noise(bg, rng)
        z[200:260, 300:360] = bad
        assert det.detect(z, B).chosen is None


def test_empty_scene_gives_no_detection() -> None:
    rng = np.random.default_rng(13)
    B = background(rng, floor(3.5), n=10)
    det = Detector()
    for _ in range(10):
        res = det.detect(apply_kinect_noise(floor(3.5), rng), B)
        assert res.chosen is None and not res.detections


def test_selection_strategies() -> None:
    rng = np.random.default_rng(14)
    B = background(rng, floor())
    near = np.array([0.5, 0.0, 1.2])  # furthest from the floor and nearest to the camera
    far = np.array([-0.5, 0.2, 2.1])
    z = apply_kinect_noise(with_disk(with_disk(floor(), near, 0.03), far, 0.04), rng)
    picks = {}
    for s in ("furthest_from_background", "nearest_camera", "nearest_previous"):
        res = Detector(DetectorOptions(selection=s)).detect(z, B, previous_p_K=far + 0.05)
        assert len(res.detections) == 2
        picks[s] = res.chosen.p_K
    assert np.linalg.norm(picks["furthest_from_background"] - near) < 0.01
    assert np.linalg.norm(picks["nearest_camera"] - near) < 0.01
    assert np.linalg.norm(picks["nearest_previous"] - far) < 0.01
    # "nearest_camera" differs from "furthest" when the background is uneven
    bg = floor()
    bg[:, 320:] = 1.8  # a table top on the right half
    B2 = background(rng, bg)
    a, b = np.array([-0.4, 0.0, 1.6]), np.array([0.4, 0.0, 1.5])  # 0.9 m vs 0.3 m above
    z = apply_kinect_noise(with_disk(with_disk(bg, a, 0.04), b, 0.04), rng)
    fb = Detector(DetectorOptions(selection="furthest_from_background")).detect(z, B2).chosen
    nc = Detector(DetectorOptions(selection="nearest_camera")).detect(z, B2).chosen
    assert np.linalg.norm(fb.p_K - a) < 0.01 and np.linalg.norm(nc.p_K - b) < 0.01


def test_size_filter_rejects_large_and_small_blobs() -> None:
    rng = np.random.default_rng(15)
    B = background(rng, floor())
    z = with_disk(with_disk(floor(), np.array([0.5, 0, 1.5]), 0.25), np.array([-0.5, 0, 1.5]), 0.04)
    res = Detector().detect(apply_kinect_noise(z, rng), B)
    assert len(res.detections) == 1 and res.chosen.p_K[0] < 0
    assert any(d.radius_m > 0.2 for d in res.rejected)


def test_beyond_4m_never_a_wrong_position() -> None:
    rng = np.random.default_rng(16)
    wall = floor(6.0)  # beyond range: the sensor returns nothing
    B = background(rng, wall)
    det = Detector()
    for zc in (4.3, 5.0):
        p = np.array([0.0, 0.0, zc])
        noisy = apply_kinect_noise(with_disk(wall, p, 0.06), rng)
        assert det.detect(noisy, B).chosen is None
        exact = with_disk(np.full((H, W), np.nan, np.float32), p, 0.06)  # a far-mode reading
        assert det.detect(exact, B).chosen is None


def test_filter_rejects_outlier_and_coasts() -> None:
    f = PositionFilter(FilterOptions(meas_sigma_m=0.005, max_coast_s=0.2))
    rng = np.random.default_rng(17)
    v = np.array([0.5, -0.2, 0.1])
    dt = 1 / 30
    for i in range(30):
        assert f.step(i * dt, [np.array([0, 0, 1.0]) + v * i * dt + rng.normal(0, 0.005, 3)]) == 0
    t = 30 * dt
    truth = np.array([0, 0, 1.0]) + v * t
    assert f.step(t, [truth + np.array([0.5, 0.0, 0.0])]) is None  # jump: rejected
    assert f.step(t + dt, [truth + v * dt + np.array([0.3, 0.3, 0]), truth + v * dt]) == 1
    t0 = t + dt
    for k in range(1, 4):  # three missed frames: predicted
        assert f.step(t0 + k * dt, []) is None
        assert f.valid_at(t0 + k * dt)
        p_true = np.array([0, 0, 1.0]) + v * (t0 + k * dt)
        assert np.linalg.norm(f.predict_position(t0 + k * dt) - p_true) < 0.01
    assert not f.valid_at(t0 + 0.5)  # lost after max_coast_s


def _tracker_frames(mode: str, rng: np.random.Generator):
    opts = from_dict(KinectTrackerOptions, {"mode": mode, "background": {"n_frames": 5}})
    tr = KinectTracker(opts)
    T = opts.T_KtoW_matrix
    for i in range(5):
        assert tr.feed(DepthFrame(i / 30, i / 30 + 0.02, apply_kinect_noise(floor(), rng))) == []
    return tr, T


def test_tracker_pose_in_world_with_attitude() -> None:
    rng = np.random.default_rng(18)
    tr, T = _tracker_frames("both", rng)
    yaw90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert tr.feed(Attitude(0.0, np.array([1.0, 0, 0, 0]), 0, 0, 0)) == []
    tr.feed(Attitude(0.4, yaw90, 0, 0, 90))
    p_W = np.array([0.3, -0.2, 1.0])  # 1.5 m below the ceiling Kinect
    p_K = (np.linalg.inv(T) @ np.append(p_W, 1))[:3]
    out = tr.feed(DepthFrame(0.2, 0.22, apply_kinect_noise(with_disk(floor(), p_K, 0.04), rng)))
    raw, filt = out
    assert raw.source == "kinect_raw" and filt.source == "kinect_filtered"
    assert raw.valid and raw.t == 0.2 and raw.t_receive == 0.22
    assert np.linalg.norm(raw.p_BinW - p_W) < 0.01
    yaw45 = np.array([np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])
    assert np.allclose(raw.q_WtoB_wxyz, yaw45, atol=1e-9)
    assert filt.valid and filt.t == pytest.approx(0.22 + tr.opts.filter.output_lead_s)
    empty = tr.feed(DepthFrame(0.3, 0.32, apply_kinect_noise(floor(), rng)))
    assert not empty[0].valid and np.isnan(empty[0].p_BinW).all()
    assert empty[1].valid  # coasting


def test_tracker_options_are_validated() -> None:
    with pytest.raises(ScenarioError, match="mode"):
        from_dict(KinectTrackerOptions, {"mode": "smooth"}, file="s.yaml", key="kinect")
    with pytest.raises(ScenarioError, match="rigid"):
        KinectTrackerOptions(T_KtoW=tuple(np.eye(4).ravel() * 2))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda a: np.linalg.norm(a) > 0.1),
       st.floats(-np.pi, np.pi), st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.integers(0, 1000))
def test_calibration_recovers_transform(axis, angle, t, seed) -> None:
    rng = np.random.default_rng(seed)
    R = _rotation(np.array(axis), angle)
    p_K = rng.uniform([-1, -1, 1], [1, 1, 3], (40, 3))
    p_W = p_K @ R.T + np.array(t) + rng.normal(0, 0.003, (40, 3))
    fit = estimate_extrinsic(p_K, p_W)
    assert np.allclose(fit.T_KtoW[:3, :3], R, atol=0.01)
    assert np.allclose(fit.T_KtoW[:3, 3], t, atol=0.01)
    assert 0.002 < fit.rmse_m < 0.008


def test_calibration_rejects_degenerate_input() -> None:
    line = np.outer(np.linspace(0, 1, 10), [1.0, 0, 0])
    with pytest.raises(CalibrationError, match="collinear"):
        estimate_extrinsic(line, line)
    with pytest.raises(CalibrationError, match="at least 3"):
        estimate_extrinsic(np.zeros((2, 3)), np.zeros((2, 3)))


def test_rotor_discs_merge_into_the_body_centre() -> None:
    rng = np.random.default_rng(19)
    B = background(rng, floor())
    c = np.array([0.1, -0.1, 1.5])
    z = floor()
    for dx, dy in [(0.03, 0.03), (-0.03, 0.03), (0.03, -0.03), (-0.03, -0.03)]:
        z = with_disk(z, c + np.array([dx, dy, 0.0]), 0.02)  # 4 cm discs, 2 cm gaps
    z = apply_kinect_noise(z, rng)
    merged = Detector().detect(z, B)
    parts = Detector(DetectorOptions(merge_distance_m=0.0)).detect(z, B)
    assert len(parts.detections) == 4 and len(merged.detections) == 1
    assert np.linalg.norm(merged.chosen.p_K - c) < 0.01
    assert np.linalg.norm(parts.chosen.p_K - c) > 0.03
