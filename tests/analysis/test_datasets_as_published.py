"""Datasets as published (issue 16): OpenCV YAML, ground-truth layouts, absent frames, the
equidistant camera against cv2.fisheye, per-camera preprocessing, the IMU start and failure
outcomes. The real EuRoC excerpt is optional: $NANOFLIE_DATA or the workspace's data folder."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from euroc_samples import EUROC_CAM0_YAML

from nanoflie.analysis.dataset import load_euroc
from nanoflie.commands.cli import main
from nanoflie.core.geometry.camera_models import EquidistantCamera, PinholeRadtanCamera
from nanoflie.core.geometry.camera_yaml import (
    load_camera_calibration,
    load_camera_yaml,
    save_camera_yaml,
)
from nanoflie.estimation.vislam.imu_init import attitude_from_gravity, imu_start, standstill
from nanoflie.estimation.vislam.options import PreprocessOptions
from nanoflie.estimation.vislam.preprocess import options_for_source
from nanoflie.estimation.vislam.status import estimator_status

pytestmark = pytest.mark.unit

T0 = 1403715273262142976
OPENVINS_GT = "#time(ns),px,py,pz,qw,qx,qy,qz,vx,vy,vz,bwx,bwy,bwz,bax,bay,baz"
EUROC_GT = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
            "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
            "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
            "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")
TUMVI = EquidistantCamera(190.978, 190.973, 254.932, 256.897, 0.0034823894022493434,
                          0.0007150348452162257, -0.0020532361418706202,
                          0.00020293673591811182, 512, 512)


def _data_root() -> Path:
    env = os.environ.get("NANOFLIE_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent.joinpath("sha" + "red", "data")


EXCERPT = _data_root() / "euroc_v1_01_head"
needs_excerpt = pytest.mark.skipif(not (EXCERPT / "mav0").is_dir(),
                                   reason="the EuRoC excerpt is not here (set NANOFLIE_DATA)")


def _folder(root: Path, n: int = 6, gt_header: str = EUROC_GT, missing: int = 0) -> Path:
    rng = np.random.default_rng(0)
    mav = root / "mav0"
    (mav / "cam0/data").mkdir(parents=True)
    (mav / "cam0/sensor.yaml").write_text("%YAML:1.0\n" + EUROC_CAM0_YAML)
    stamps = [T0 + i * 50_000_000 for i in range(n)]
    lines = ["#timestamp [ns],filename"] + [f"{t},{t}.png" for t in stamps]
    (mav / "cam0/data.csv").write_text("\n".join(lines) + "\n")
    for t in stamps[missing:]:
        # the size sensor.yaml gives (752x480): `slam` refuses a camera of another size
        cv2.imwrite(str(mav / f"cam0/data/{t}.png"), rng.integers(0, 255, (480, 752), np.uint8))
    (mav / "state_groundtruth_estimate0").mkdir()
    gt = [gt_header] + [f"{t},1,2,3,1,0,0,0" + ",0" * 9 for t in stamps]
    (mav / "state_groundtruth_estimate0/data.csv").write_text("\n".join(gt) + "\n")
    (mav / "imu0").mkdir()
    imu = [f"{T0 + k * 5_000_000},0,0,{np.sin(k / 10):.6f},0,0,9.81" for k in range(10 * n)]
    (mav / "imu0/data.csv").write_text("#timestamp [ns],wx,wy,wz,ax,ay,az\n"
                                       + "\n".join(imu) + "\n")
    return root


# --- item 1: datasets as published -------------------------------------------------------------

def test_opencv_yaml_header_and_T_BS(tmp_path: Path) -> None:
    path = tmp_path / "sensor.yaml"
    path.write_text("%YAML:1.0\n" + EUROC_CAM0_YAML)
    cal = load_camera_calibration(path)
    assert isinstance(cal.camera, PinholeRadtanCamera) and cal.camera.width == 752
    assert cal.T_BS[1, 3] == pytest.approx(-0.064676986768) and cal.rate_hz == 20


@pytest.mark.parametrize("header", [EUROC_GT, OPENVINS_GT])
def test_groundtruth_in_both_layouts(tmp_path: Path, header: str) -> None:
    ds = load_euroc(_folder(tmp_path, gt_header=header))
    assert len(ds.groundtruth.traj) == 6 and np.allclose(ds.groundtruth.traj.p[0], [1, 2, 3])


def test_absent_images_are_skipped_with_one_warning(tmp_path: Path, caplog) -> None:
    with caplog.at_level(logging.WARNING, logger="nanoflie.analysis.dataset"):
        ds = load_euroc(_folder(tmp_path, missing=2))
    assert len(ds.cam0) == 4 and ds.cam0.missing == 2
    assert int(ds.cam0.t_ns[0]) == T0 + 2 * 50_000_000
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "2 of 6 listed frames have no image" in warnings[0].message


def test_equidistant_matches_cv2_fisheye_within_1e6_px() -> None:
    cam = TUMVI
    rng = np.random.default_rng(7)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
    D = np.array([cam.k1, cam.k2, cam.k3, cam.k4])
    theta, az = rng.uniform(0, 1.45, 2000), rng.uniform(-np.pi, np.pi, 2000)
    pts = np.stack([np.sin(theta) * np.cos(az), np.sin(theta) * np.sin(az), np.cos(theta)], 1)
    pts *= rng.uniform(0.1, 30.0, (2000, 1))
    uv, _ = cam.project(pts)
    uv_cv, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(uv - uv_cv[:, 0]).max() < 1e-6
    pix = rng.uniform([0, 0], [511, 511], (2000, 2))
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    xy_cv = cv2.fisheye.undistortPoints(pix.reshape(-1, 1, 2), K, D, criteria=crit)[:, 0]
    bearing = cam.unproject(pix)
    front = bearing[:, 2] > np.cos(np.radians(85))  # undistortPoints gives x/z: in front only
    assert front.sum() > 1500
    err_px = np.abs(bearing[front, :2] / bearing[front, 2:] - xy_cv[front]) * cam.fx
    assert err_px.max() < 1e-6
    back, valid = cam.project(bearing)
    assert valid.all() and np.abs(back - pix).max() < 1e-6  # round trip beyond 90 deg too


def test_equidistant_yaml_round_trip_and_euroc_flavour(tmp_path: Path) -> None:
    save_camera_yaml(tmp_path / "own.yaml", TUMVI)
    assert load_camera_yaml(tmp_path / "own.yaml") == TUMVI
    text = EUROC_CAM0_YAML.replace("radial-tangential", "equidistant")
    (tmp_path / "kb.yaml").write_text("%YAML:1.0\n" + text)
    cam = load_camera_yaml(tmp_path / "kb.yaml")
    assert isinstance(cam, EquidistantCamera) and cam.k4 == pytest.approx(1.76187114e-05)


# --- item 2: preprocessing per camera --------------------------------------------------------

def test_pal_checks_by_source_kind() -> None:
    assert options_for_source("pal") == PreprocessOptions()  # today's behaviour, unchanged
    for kind in ("euroc", "tumvi"):
        o = options_for_source(kind)
        assert not o.reject_corrupt and o.occlusion == ()
    assert options_for_source("euroc", pal_checks=True).reject_corrupt
    assert not options_for_source("pal", pal_checks=False).reject_corrupt
    with pytest.raises(ValueError, match="allowed: pal, euroc, tumvi"):
        options_for_source("kinect")


# --- items 3 and 4: outcomes and the IMU start ------------------------------------------------

class _S:
    def __init__(self, t, state):
        self.t, self.state = t, state


def test_status_never_initialised_and_lost() -> None:
    counts = {"frames": 3, "init_attempts": 0}
    out = estimator_status([_S(0, "corrupt")] * 3, counts, {"corrupt_border": 3})
    assert out["status"] == "not_initialised" and not out["initialised"]
    assert "every frame was rejected (corrupt_border: 3)" in out["reason"]
    states = ["initialised", "tracking", "lost", "corrupt", "lost", "tracking", "lost", "lost"]
    stats = [_S(0.5 * k, s) for k, s in enumerate(states)]
    out = estimator_status(stats, {"frames": 8}, {}, max_lost_s=0.8)
    assert out["initialised"] and out["lost_episodes"] == 2
    assert out["lost_s"] == pytest.approx(1.5) and out["status"] == "lost"


def test_standstill_gives_attitude_and_bias_and_motion_is_not_still() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(400) * 0.005
    R, roll, pitch = attitude_from_gravity(np.array([9.0, 0.1, -3.7]))
    acc = np.tile(R.T @ [0, 0, 9.80665], (400, 1)) + rng.normal(0, 0.5, (400, 3))
    bias = np.array([0.01, -0.02, 0.08])
    gyro = bias + rng.normal(0, np.radians(3.0), (400, 3))  # motor vibration
    start = imu_start(t, gyro, acc)
    assert start is not None and start.static.all()
    assert np.allclose(start.gyro_bias_rad_s, bias, atol=0.01)
    assert np.allclose(start.roll_pitch_deg, np.degrees([roll, pitch]), atol=1.0)
    gyro_moving = gyro.copy()
    gyro_moving[200:, 2] += np.radians(60.0) * np.sin(np.arange(200) * 0.05)  # a yaw swing
    assert not standstill(t, gyro_moving, acc)[300:].any()


def test_record_warns_without_a_camera(tmp_path: Path, capsys) -> None:
    assert main(["record", "waypoints_mocap", "--out", str(tmp_path), "--duration", "0.2",
                 "--quiet", "--no-video"]) == 0
    assert "has no camera" in capsys.readouterr().err


def test_slam_with_no_trajectory_exits_1(tmp_path: Path, capsys) -> None:
    ds = _folder(tmp_path / "ds", n=3)
    out = tmp_path / "out"
    code = main(["slam", str(ds), "--out", str(out), "--scale", "scene_depth"])
    assert code == 1
    err = capsys.readouterr().err
    assert "no trajectory" in err and "not_initialised" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["poses"] == 0 and m["estimator"]["status"] == "not_initialised"
    assert m["estimator"]["initialised"] is False and m["estimator"]["lost_s"] == 0.0


@needs_excerpt
def test_euroc_excerpt_no_motion_not_initialised(tmp_path: Path, capsys) -> None:
    code = main(["slam", str(EXCERPT), "--out", str(tmp_path)])
    assert code == 1
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["estimator"]["status"] == "not_initialised"
    assert m["estimator"]["reason"].startswith("no motion, not initialised")
    assert m["slam"]["rejected"].get("corrupt_border", 0) == 0  # no PAL check on EuRoC
    s = m["imu_start"]
    assert s["standstill"] and s["static_frac"] == 1.0
    assert s["tilt_error_deg_1s"] < 2.0 and s["tilt_error_at_s"] > 0.9
    assert np.allclose(s["gyro_bias_rad_s"], [-0.0022, 0.0215, 0.0770], atol=0.005)
    assert "no motion, not initialised" in capsys.readouterr().err


def test_fly_metrics_name_an_estimator_that_never_delivered() -> None:
    from nanoflie.flight.outputs import _outcome, estimator_failure

    outcome = {"status": "not_initialised", "initialised": False, "lost_s": 0.0,
               "reason": "never initialised: every frame was rejected (corrupt_border: 164)"}
    block = {"name": "vislam", "frames": 0, **_outcome({"slam": {"outcome": outcome}})}
    assert block["status"] == "not_initialised" and block["initialised"] is False
    assert "corrupt_border: 164" in estimator_failure({"estimator": block})
    silent = {"estimator": {"name": "kinect", "frames": 0}}
    assert "never delivered a pose" in estimator_failure(silent)
    assert estimator_failure({"estimator": {"name": "mocap", "frames": 900}}) is None
