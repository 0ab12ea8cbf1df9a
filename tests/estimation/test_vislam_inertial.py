"""The raw IMU in the SLAM: preintegration, visual-inertial alignment, the gyro parallax gate."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

from nanoflie.estimation.vislam.inertial import (
    AlignNode,
    ImuBuffer,
    align_visual_inertial,
    gyro_parallax_deg,
    preintegrate,
    rotation_angle_deg,
    so3_exp,
)

pytestmark = pytest.mark.unit

G = np.array([0.0, 0.0, -9.80665])
P_CinB = np.array([0.02, 0.0, 0.01])


def _Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _motion(t: float, still: bool = False):
    """(p, v, a, yaw, yaw rate) of a body swinging in x, y, z and yaw; None-moving if ``still``."""
    if still:
        return np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0
    p = np.array([0.3 * math.sin(2 * t), 0.2 * math.cos(1.5 * t), 0.5 + 0.2 * math.sin(3 * t)])
    v = np.array([0.6 * math.cos(2 * t), -0.3 * math.sin(1.5 * t), 0.6 * math.cos(3 * t)])
    a = np.array([-1.2 * math.sin(2 * t), -0.45 * math.cos(1.5 * t), -1.8 * math.sin(3 * t)])
    return p, v, a, 0.3 * math.sin(t), 0.3 * math.cos(t)


def _imu(bias: np.ndarray, rate: float = 400.0, t_end: float = 3.2, motion=_motion):
    buf = ImuBuffer(horizon_s=100.0)
    for k in range(int(t_end * rate) + 1):
        t = k / rate
        _, _, a, yaw, rate_z = motion(t)
        R = _Rz(yaw)
        buf.add(t, np.array([0.0, 0.0, rate_z]), R.T @ (a - G) + bias)
    return buf


def _nodes(scale: float, t_end: float = 3.0, dt: float = 0.1, motion=_motion):
    """Up-to-scale camera positions (metric / ``scale``) and body rotations."""
    out = []
    for t in np.arange(0.0, t_end + 1e-9, dt):
        p, _, _, yaw, _ = motion(t)
        R = _Rz(yaw)
        out.append(AlignNode(float(t), R, (p + R @ P_CinB) / scale))
    return out


def test_preintegration_matches_the_motion() -> None:
    """At 100 Hz, as the telemetry comes: the midpoint rule has no half-sample lag (holding
    each sample to the next one is 0.07 deg, 8 mm and 18 mm/s off here)."""
    buf = _imu(np.zeros(3), rate=100.0)
    pre = preintegrate(buf, 0.505, 1.5)  # the span starts between two samples
    p0, v0, _, yaw0, _ = _motion(0.505)
    p1, v1, _, yaw1, _ = _motion(1.5)
    R0 = _Rz(yaw0)
    assert rotation_angle_deg(pre.dR.T @ R0.T @ _Rz(yaw1)) < 0.005
    dt = 1.5 - 0.505
    np.testing.assert_allclose(p0 + v0 * dt + 0.5 * G * dt**2 + R0 @ pre.alpha, p1, atol=5e-4)
    np.testing.assert_allclose(v0 + G * dt + R0 @ pre.beta, v1, atol=5e-4)


def test_alignment_recovers_scale_and_accelerometer_bias() -> None:
    bias = np.array([0.05, -0.03, 0.08])
    res = align_visual_inertial(_nodes(2.0), _imu(bias), P_CinB, visual_sigma=0.002)
    assert res.ok, res.reason
    assert res.scale == pytest.approx(2.0, rel=0.01)
    assert res.scale_std < 0.05 * res.scale
    np.testing.assert_allclose(res.acc_bias, bias, atol=0.02)
    _, v, _, _, _ = _motion(1.0)
    np.testing.assert_allclose(res.velocities_S[10], v, atol=0.03)


def test_without_acceleration_the_scale_is_refused() -> None:
    def cruise(t: float, still: bool = False):
        return np.array([0.4 * t, 0.0, 1.0]), np.array([0.4, 0.0, 0.0]), np.zeros(3), 0.0, 0.0

    res = align_visual_inertial(_nodes(2.0, motion=cruise), _imu(np.zeros(3), motion=cruise),
                                np.zeros(3))
    assert not res.ok and "not observable" in res.reason


def test_noisy_positions_do_not_shrink_the_scale() -> None:
    """The positions are the observations, not a regressor: 5 mm of white noise on the nodes
    (1.4 cm of motion between them at most) leaves the scale unbiased. With the scale
    multiplying the measured positions it came out 13 % low (errors in variables)."""
    rng = np.random.default_rng(3)
    buf, nodes = _imu(np.zeros(3), rate=100.0), _nodes(2.0)
    scales = []
    for _ in range(10):
        noisy = [AlignNode(n.t, n.R_BtoS, n.p_CinS + rng.normal(0.0, 0.0025, 3)) for n in nodes]
        scales.append(align_visual_inertial(noisy, buf, P_CinB, visual_sigma=0.0025).scale)
    assert np.mean(scales) == pytest.approx(2.0, rel=0.01)


def test_the_node_rotations_come_from_the_gyro() -> None:
    """The tracked rotations only turn the gyro's chain as a whole: 0.3 deg of noise on each
    moves the scale by less than 0.05 % (0.3 % spread when they were used directly)."""
    rng = np.random.default_rng(4)
    buf, nodes = _imu(np.zeros(3), rate=100.0), _nodes(2.0)
    clean = align_visual_inertial(nodes, buf, P_CinB, visual_sigma=0.002).scale
    for _ in range(3):
        noisy = [AlignNode(n.t, n.R_BtoS @ so3_exp(rng.normal(0.0, math.radians(0.3), 3)),
                           n.p_CinS) for n in nodes]
        s = align_visual_inertial(noisy, buf, P_CinB, visual_sigma=0.002).scale
        assert s == pytest.approx(clean, rel=5e-4)


def test_gyro_parallax_is_zero_for_a_turning_camera_that_does_not_move() -> None:
    rng = np.random.default_rng(1)
    R_CtoB = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    X = rng.uniform([-1, -1, 2], [1, 1, 4], (80, 3))  # points in camera 0
    dR = _Rz(math.radians(6.0))  # the body turned 6 deg about z between the frames
    R_C1toC0 = R_CtoB.T @ dR @ R_CtoB
    b0 = X / np.linalg.norm(X, axis=1, keepdims=True)
    x1 = X @ R_C1toC0  # C1 coordinates: R_C0toC1 x
    b1 = x1 / np.linalg.norm(x1, axis=1, keepdims=True)
    assert gyro_parallax_deg(b0, b1, dR, R_CtoB) < 1e-6
    assert gyro_parallax_deg(b0, b1, np.eye(3), R_CtoB) > 5.0  # not de-rotated: "parallax"
    x1t = (X - np.array([0.3, 0.0, 0.0])) @ R_C1toC0  # moved 0.3 m sideways too
    b1t = x1t / np.linalg.norm(x1t, axis=1, keepdims=True)
    assert gyro_parallax_deg(b0, b1t, dR, R_CtoB) > 3.0


def _data_root() -> Path:
    env = os.environ.get("NANOFLIE_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent.joinpath("sha" + "red", "data")


EXCERPT = _data_root() / "euroc_v1_01_head"


@pytest.mark.skipif(not (EXCERPT / "mav0").is_dir(), reason="the EuRoC excerpt is not here")
@pytest.mark.parametrize("gate_deg", [1.0, 0.0])
def test_gyro_gate_refuses_a_first_map_from_a_static_camera(gate_deg: float) -> None:
    """The EuRoC excerpt stands still; started level, the attitude prior turns while it
    converges and passes the disparity test. The gyro parallax gate alone refuses the map."""
    import nanoflie.commands.slam as off
    from nanoflie.analysis.dataset import load_euroc
    from nanoflie.estimation.vislam.imu_init import imu_start
    from nanoflie.estimation.vislam.manager import VisualInertialSlam

    ds = load_euroc(EXCERPT)
    opts = off._slam_options(ds, "scene_depth", "euroc")
    opts = dataclasses.replace(opts, rotation="prior", init=dataclasses.replace(
        opts.init, min_gyro_parallax_deg=gate_deg))
    slam = VisualInertialSlam(ds.camera(), opts, np.random.default_rng(0))
    slam.gyro_bias_rad_s = imu_start(ds.imu.t, ds.imu.gyro_B_rad_s, ds.imu.acc_B_m_s2
                                     ).gyro_bias_rad_s
    t_att, q_att = off._attitudes(ds, None)  # no standstill start: the prior starts level
    try:
        poses = off._feed_frames(slam, ds, ds.cam0.frames, False, t_att, q_att)
    finally:
        slam.close()
    if gate_deg > 0:
        assert poses == [] and slam.rejected()["low_parallax"] >= 5
        assert slam.init_gyro_parallax_deg < 0.1
    else:  # the failure the gate exists for: a map from a camera that does not move
        assert len(poses) > 0


@pytest.mark.skipif(not (EXCERPT / "mav0").is_dir(), reason="the EuRoC excerpt is not here")
def test_images_own_rotation_refuses_a_first_map_from_a_static_camera() -> None:
    """With ``rotation: gyro`` (the default on a raw IMU) the first map's rotation is the
    images' own: a camera that does not move shows no parallax once de-rotated by it, even
    with no IMU standstill gate and the gyro bias left in."""
    import nanoflie.commands.slam as off
    from nanoflie.analysis.dataset import load_euroc
    from nanoflie.estimation.vislam.manager import VisualInertialSlam

    ds = load_euroc(EXCERPT)
    opts = off._slam_options(ds, "imu", "euroc")
    assert opts.rotation == "gyro"
    slam = VisualInertialSlam(ds.camera(), opts, np.random.default_rng(0))
    try:
        poses = off._feed_frames(slam, ds, ds.cam0.frames, False, (), ())
    finally:
        slam.close()
    assert poses == [] and not slam.map.keyframes
