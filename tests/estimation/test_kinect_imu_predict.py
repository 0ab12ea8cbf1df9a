"""IMU-aided prediction of the Kinect tracking filter's delivered pose (filter.prediction: imu)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nanoflie.core.config import from_dict
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1
from nanoflie.core.messages import Attitude, DepthFrame, ImuSample
from nanoflie.estimation.kinect.options import KinectTrackerOptions
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.sim.sensors.kinect_noise import apply_kinect_noise

pytestmark = pytest.mark.unit

K = KINECT_V1
VV, UU = np.mgrid[0 : K.height, 0 : K.width].astype(np.float64)
W = 2.0 * np.pi * 0.7  # a 0.7 Hz swing in x and y, like a hover limit cycle
AMP = np.array([0.15, 0.1, 0.03])
LAG = 0.02
LEAD = 0.25


def pos(t: float) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) + AMP * np.sin(W * t + np.array([0.0, 0.5, 1.0]))


def acc(t: float) -> np.ndarray:
    return -AMP * W * W * np.sin(W * t + np.array([0.0, 0.5, 1.0]))


def tilt(t: float) -> Rotation:
    return Rotation.from_euler("xyz", [0.2 * np.sin(3 * t), -0.15 * np.cos(2 * t), 0.3 * t])


def depth(p_W: np.ndarray, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The floor at 2.5 m with a 4 cm disk at p_W, Kinect noise added."""
    z = np.full((K.height, K.width), 2.5, np.float32)
    if p_W is not None:
        u, v, zc = K.project((np.linalg.inv(T) @ np.append(p_W, 1))[:3])
        z[(UU - u) ** 2 + (VV - v) ** 2 <= (0.04 * K.fx / zc) ** 2] = zc
    return apply_kinect_noise(z, rng)


def tracker(prediction: str) -> KinectTracker:
    opts = from_dict(
        KinectTrackerOptions,
        {
            "mode": "filtered",
            "background": {"n_frames": 3},
            "filter": {"output_lead_s": LEAD, "prediction": prediction},
        },
    )
    return KinectTracker(opts, gravity=GRAVITY_M_S2)


def fly(clutter: tuple[float, float], gone: tuple[float, float], seed: int = 3):
    """Feed both trackers the same 100 Hz attitude/IMU telemetry and 30 Hz depth frames.

    During ``clutter`` a second disk 25 cm beside the vehicle is in every frame, during
    ``gone`` the vehicle is out of view. Returns the trackers and per frame (capture time,
    cv pose, imu pose, cv filter state, imu filter state, delivered positions at t, t).
    """
    rng = np.random.default_rng(seed)
    cv, imu = tracker("cv"), tracker("imu")
    T = cv.opts.T_KtoW_matrix
    for i in range(3):
        bg = depth(None, T, rng)
        for tr in (cv, imu):
            tr.feed(DepthFrame(i / 30, i / 30 + LAG, bg))
    out = []
    frame = 3
    for k in range(10, 360):
        t = k / 100
        x, y, z, w = tilt(t).as_quat()
        q = np.array([w, x, y, z])
        f_B = tilt(t).as_matrix().T @ (acc(t) + np.array([0.0, 0.0, GRAVITY_M_S2]))
        for tr in (cv, imu):
            tr.feed(Attitude(t, q, 0.0, 0.0, 0.0))
            tr.feed(ImuSample(t, np.zeros(3), f_B))
        t_c = frame / 30
        if t_c + LAG > t + 1e-9:
            continue
        frame += 1
        p = None if gone[0] <= t_c < gone[1] else pos(t_c)
        z = depth(p, T, rng)
        if clutter[0] <= t_c < clutter[1]:
            u, v, zc = K.project((np.linalg.inv(T) @ np.append(pos(t_c) + [0.25, 0, 0], 1))[:3])
            z[(UU - u) ** 2 + (VV - v) ** 2 <= (0.04 * K.fx / zc) ** 2] = zc
        (pc,) = cv.feed(DepthFrame(t_c, t_c + LAG, z))
        (pi,) = imu.feed(DepthFrame(t_c, t_c + LAG, z))
        now = [tr.filter_position(t, t) for tr in (cv, imu)]
        out.append((t_c, pc, pi, cv.filter.state, imu.filter.state, now, t))
    return cv, imu, out


def test_imu_prediction_beats_constant_velocity_and_keeps_the_gate() -> None:
    cv, imu, log = fly(clutter=(1.5, 2.4), gone=(2.4, 3.1))
    e_cv, e_imu, e_now_cv, e_now_imu = [], [], [], []
    for t_c, pc, pi, sc, si, now, t in log:
        # the gated filter itself is the same: the IMU changes only what is delivered
        assert (sc is None) == (si is None)
        assert sc is None or (np.array_equal(sc.p_W, si.p_W) and np.array_equal(sc.v_W, si.v_W))
        assert pc.valid == pi.valid and pc.t == pi.t
        if 2.4 + 0.3 + LEAD <= t_c < 3.1:  # lost after max_coast_s: nothing predicted
            assert not pi.valid and np.isnan(pi.p_BinW).all()
        if 0.8 <= t_c < 2.4:  # the track settled, the vehicle in view (with clutter after 1.5)
            e_cv.append(np.linalg.norm(pc.p_BinW - pos(pc.t)))
            e_imu.append(np.linalg.norm(pi.p_BinW - pos(pi.t)))
            e_now_cv.append(np.linalg.norm(now[0] - pos(t)))
            e_now_imu.append(np.linalg.norm(now[1] - pos(t)))
    # the vehicle back in view: a new track, and the IMU filter started again with it
    assert imu.filter.inits == 2 and imu.imu.filter.starts == 2 and log[-1][2].valid
    assert max(e_imu) < 0.15  # never pulled towards the clutter 25 cm away
    rms = {
        k: float(np.sqrt(np.mean(np.square(v))))
        for k, v in {"cv": e_cv, "imu": e_imu, "now_cv": e_now_cv, "now_imu": e_now_imu}.items()
    }
    assert rms["imu"] < 0.7 * rms["cv"], rms
    # at delivery the IMU-propagated position is within the Kinect's noise of the truth
    assert rms["now_imu"] < 0.012 and rms["now_imu"] < 0.75 * rms["now_cv"], rms


def test_prediction_option_is_validated() -> None:
    with pytest.raises(ScenarioError, match="prediction"):
        from_dict(KinectTrackerOptions, {"filter": {"prediction": "gyro"}}, key="kinect")
    with pytest.raises(ScenarioError, match="imu_accel_sigma"):
        from_dict(KinectTrackerOptions, {"filter": {"imu_accel_sigma_m_s2": 0.0}}, key="kinect")
    assert KinectTracker().imu is None  # default off
