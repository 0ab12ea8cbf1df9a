"""``nanoflie record``: a 3 s hover_mocap dataset, read back by the loader, evo and OpenCV."""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from nanoflie.analysis.dataset import load_euroc
from nanoflie.commands.cli import main
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.geometry.camera_models import FovCamera
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.flight

DURATION = 3.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec")
    assert main(["record", "hover_mocap", "--out", str(out), "--duration", str(DURATION),
                 "--seed", "3", "--quiet"]) == 0
    plain = fly(load_scenario("hover_mocap"), seed=3, duration_s=DURATION)
    return out, load_euroc(out), plain


def test_camera_stream_round_trips(recorded) -> None:
    out, ds, _ = recorded
    cam = ds.cam0
    timing = np.loadtxt(out / "mav0/cam0/timing.csv", delimiter=",", dtype=np.int64, ndmin=2)
    assert len(cam) == len(timing) >= 70  # 75 frames at 25 fps, minus any dropped
    assert np.array_equal(cam.t_ns, timing[:, 0])
    assert set(np.diff(cam.t_ns) % 40_000_000) == {0}  # whole frame periods
    assert cam.t_ns[0] == 20_000_000  # the newer field of frame 0, 20 ms after the older
    lag_ms = (timing[:, 1] - timing[:, 0]) * 1e-6
    assert lag_ms.min() >= 1.0 and 10.0 < lag_ms.mean() < 35.0  # 21 +/- 11 ms
    for t, path in cam.frames[::25]:
        assert path.name == f"{t}.png"
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert image.shape == (576, 720) and image.dtype == np.uint8 and image.std() > 10
    camera = ds.camera()
    assert isinstance(camera, FovCamera) and (camera.width, camera.height) == (720, 576)
    T = ds.cam0_T_BS
    assert T is not None and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-6)  # optical axis along body x


def test_groundtruth_is_the_flight_and_the_recorder_does_not_change_it(recorded) -> None:
    _, ds, plain = recorded
    gt = ds.groundtruth
    assert gt is not None
    assert set(np.diff(gt.t_ns)) == {4_000_000}  # 250 Hz on the physics grid
    log_t = np.asarray(plain.log.t)
    log_p = np.asarray(plain.log.p_gt)
    common = np.nonzero(np.isin(np.rint(log_t * 1e9).astype(np.int64), gt.t_ns))[0]
    assert len(common) >= 100
    idx = np.searchsorted(gt.t_ns, np.rint(log_t[common] * 1e9).astype(np.int64))
    assert np.allclose(gt.traj.p[idx], log_p[common], atol=1e-12, rtol=0)
    assert np.allclose(np.linalg.norm(gt.traj.q_wxyz, axis=1), 1.0, atol=1e-9)
    assert gt.traj.p[-1, 2] > 0.6  # it took off


def test_imu_is_at_the_firmware_rate_and_reads_gravity_at_rest(recorded) -> None:
    _, ds, plain = recorded
    imu = ds.imu
    assert imu is not None
    rate = plain.vehicle.profile.rate_hz
    assert set(np.diff(imu.t_ns)) == {round(1e9 / rate)}
    assert len(imu.t_ns) == pytest.approx(DURATION * rate, abs=2)
    rest = imu.t < 0.4
    assert np.allclose(imu.acc_B_m_s2[rest].mean(axis=0), [0.0, 0.0, GRAVITY_M_S2], atol=0.3)
    # before calibration the gyro reads the zero-rate offset the ground truth holds; the
    # firmware removes it at about 0.5 s, after which the ground-truth bias is the residual
    gt = ds.groundtruth
    still = (imu.t > 0.2) & (imu.t < 0.45)
    assert np.allclose(imu.gyro_B_rad_s[still].mean(axis=0), gt.bw[0], atol=np.radians(0.1))
    assert np.abs(gt.bw[0]).max() > np.radians(1.0)
    assert np.abs(gt.bw[-1]).max() < np.radians(0.1)
    # integrating the calibrated gyro over the last second reproduces the true rotation
    from scipy.spatial.transform import Rotation

    t0_ns, t1_ns = 2_000_000_000, 3_000_000_000
    i0, i1 = (int(np.searchsorted(gt.t_ns, t)) for t in (t0_ns, t1_ns - 4_000_000))
    rot = Rotation.from_quat(gt.traj.q_wxyz[i0], scalar_first=True)
    for k in np.nonzero((imu.t_ns >= gt.t_ns[i0]) & (imu.t_ns < gt.t_ns[i1]))[0]:
        rot = rot * Rotation.from_rotvec(imu.gyro_B_rad_s[k] / rate)
    true = Rotation.from_quat(gt.traj.q_wxyz[i1], scalar_first=True)
    moved = np.degrees((Rotation.from_quat(gt.traj.q_wxyz[i0], scalar_first=True).inv()
                        * true).magnitude())
    error = np.degrees((rot.inv() * true).magnitude())
    assert error < 0.1 and error < 0.25 * moved, (error, moved)


def test_barometers_show_the_spin_up_dip_and_the_climb(recorded) -> None:
    _, ds, _ = recorded
    baro, ref, gt = ds.baro, ds.baro_ref, ds.groundtruth
    assert baro is not None and ref is not None and gt is not None
    assert len(baro.t_ns) == pytest.approx(90 * DURATION, abs=2)
    assert np.array_equal(baro.t_ns, ref.t_ns)
    agl = baro.asl_m - ref.asl_m  # eq. 6.10
    agl -= agl[baro.t < 0.4].mean()  # zeroed on the ground, as in the thesis
    z = np.interp(baro.t, gt.traj.t, gt.traj.p[:, 2]) - gt.traj.p[0, 2]
    spin_up = (baro.t > 0.5) & (z < 0.05)
    assert spin_up.sum() > 5
    assert agl[spin_up].min() < -0.4  # rotor wash reads as a dip (thesis fig. 7.6)
    late = baro.t > 2.5
    assert np.mean(agl[late] - z[late]) == pytest.approx(0.0, abs=0.25)


def test_attitude_telemetry_is_recorded(recorded) -> None:
    _, ds, _ = recorded
    att = ds.attitude
    assert att is not None and len(att.t_ns) == pytest.approx(100 * DURATION, abs=5)
    assert np.allclose(np.linalg.norm(att.q_WtoB_wxyz, axis=1), 1.0, atol=1e-6)
    assert np.all(np.abs(att.rpy_deg[:, :2]) < 20.0)


def test_evo_reads_the_groundtruth(recorded) -> None:
    out, ds, _ = recorded
    evo = Path(sys.executable).parent / "evo_traj"
    r = subprocess.run([str(evo), "euroc", "data.csv", "--save_as_tum"], capture_output=True,
                       text=True, timeout=120, cwd=out / "mav0/state_groundtruth_estimate0")
    assert r.returncode == 0, r.stderr
    assert str(len(ds.groundtruth.t_ns)) in r.stdout  # "... N poses, ..."
    tum = np.loadtxt(out / "mav0/state_groundtruth_estimate0/data.tum")
    assert np.allclose(tum[:, 1:4], ds.groundtruth.traj.p, atol=1e-6)


def test_video_opens_with_the_hardware_camera_adapter(recorded) -> None:
    from nanoflie.hardware.camera import VideoCaptureSource

    out, ds, _ = recorded
    with VideoCaptureSource(str(out / "mav0/cam0/video.avi")) as source:
        frames = list(source)
    assert len(frames) == len(ds.cam0)
    assert frames[0].image.shape == (576, 720)
    t = np.array([f.t_receive for f in frames])
    assert np.all(np.diff(t) >= 0) and np.allclose(
        [f.t_receive - f.t_capture for f in frames], 0.021)
    png = cv2.imread(str(ds.cam0.paths[10]), cv2.IMREAD_GRAYSCALE).astype(float)
    assert np.abs(frames[10].image.astype(float) - png).mean() < 8.0  # MJPG is lossy


def test_record_rejects_a_bad_sensor_block(tmp_path, capsys) -> None:
    assert main(["record", "hover_mocap", "--out", str(tmp_path), "--duration", "1",
                 "--set", "vehicle.baro.osr=300", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "vehicle.baro.osr" in err and "4096" in err
    assert not (tmp_path / "mav0").exists()
