"""TUM-VI's EuRoC export: mav0/ without sensor.yaml, Kalibr's camchain.yaml, mocap0 truth."""

from __future__ import annotations

import argparse
import copy
import json

import cv2
import numpy as np
import pytest
import yaml

import nanoflie.commands.slam as offline
from nanoflie.analysis.dataset import load_euroc
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.camera_models import EquidistantCamera
from nanoflie.core.geometry.camera_yaml import load_camera_calibration

pytestmark = pytest.mark.unit

INTRINSICS = [190.5, 190.25, 254.75, 256.5]
COEFFS = [0.0035, 0.0007, -0.002, 0.0002]


def _T_cam_imu() -> np.ndarray:
    R, _ = cv2.Rodrigues(np.array([0.3, -1.2, 0.1]))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.04, -0.07, -0.01]
    return T


def _camchain(T: np.ndarray) -> dict:
    block = {"T_cam_imu": T.tolist(), "camera_model": "pinhole",
             "distortion_coeffs": list(COEFFS), "distortion_model": "equidistant",
             "intrinsics": list(INTRINSICS), "resolution": [512, 512],
             "rostopic": "/cam0/image_raw"}
    cam1 = {**copy.deepcopy(block), "intrinsics": [191.0, 191.0, 250.0, 250.0]}
    return {"cam0": block, "cam1": cam1}  # no shared lists: the dump has no YAML aliases


@pytest.fixture
def tumvi(tmp_path):
    """A small synthetic TUM-VI sequence folder: camchain.yaml under dso/, as published."""
    seq = tmp_path / "dataset-room1_512_16"
    mav = seq / "mav0"
    (mav / "cam0/data").mkdir(parents=True)
    rng = np.random.default_rng(0)
    rows = ["#timestamp [ns],filename"]
    for k in range(4):
        stamp = 1520530308199447626 + k * 50_000_000
        img = rng.integers(0, 255, (512, 512), dtype=np.uint8)
        cv2.imwrite(str(mav / "cam0/data" / f"{stamp}.png"), img)
        rows.append(f"{stamp},{stamp}.png")
    (mav / "cam0/data.csv").write_text("\n".join(rows) + "\n")
    (mav / "imu0").mkdir()
    t0 = 1520530308199447626 - 100_000_000
    imu = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
           "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"]
    imu += [f"{t0 + k * 5_000_000},0.001,-0.002,0.0005,0.1,0.05,9.81" for k in range(80)]
    (mav / "imu0/data.csv").write_text("\n".join(imu) + "\n")
    (mav / "mocap0").mkdir()
    gt = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
          "q_RS_y [],q_RS_z []"]
    gt += [f"{t0 + k * 8_000_000},{0.9 + 0.001 * k},1.5,1.2,1.0,0.0,0.0,0.0" for k in range(50)]
    (mav / "mocap0/data.csv").write_text("\n".join(gt) + "\n")
    (seq / "dso").mkdir()
    (seq / "dso/camchain.yaml").write_text(yaml.safe_dump(_camchain(_T_cam_imu())))
    return seq


def test_tumvi_loads_without_a_camera_file(tumvi) -> None:
    ds = load_euroc(tumvi)
    cam = ds.camera()
    assert isinstance(cam, EquidistantCamera)
    assert (cam.width, cam.height) == (512, 512)
    assert [cam.fx, cam.fy, cam.cx, cam.cy] == INTRINSICS
    assert [cam.k1, cam.k2, cam.k3, cam.k4] == COEFFS
    assert offline.source_kind(cam) == "tumvi"
    np.testing.assert_allclose(ds.cam0_T_BS @ _T_cam_imu(), np.eye(4), atol=1e-12)
    assert len(ds.cam0) == 4 and ds.imu is not None
    gt = ds.groundtruth.traj
    assert len(gt) == 50 and gt.p[0].tolist() == [0.9, 1.5, 1.2]


def test_camchain_in_mav0_and_as_camera_file(tumvi) -> None:
    chain = tumvi / "dso/camchain.yaml"
    calib = load_camera_calibration(chain)  # also what `nanoflie slam --camera` reads
    assert isinstance(calib.camera, EquidistantCamera)
    chain.rename(tumvi / "mav0/camchain.yaml")
    assert isinstance(load_euroc(tumvi).camera(), EquidistantCamera)


def test_a_bad_camchain_names_the_key(tmp_path) -> None:
    doc = _camchain(_T_cam_imu())
    doc["cam0"]["distortion_model"] = "fov"
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match="distortion_model"):
        load_camera_calibration(tmp_path / "c.yaml")
    doc = _camchain(_T_cam_imu())
    doc["cam0"]["T_cam_imu"] = [[1, 0, 0], [0, 1, 0]]
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match="T_cam_imu"):
        load_camera_calibration(tmp_path / "c.yaml")


def test_slam_runs_on_tumvi_with_no_camera_option(tumvi, tmp_path) -> None:
    parser = argparse.ArgumentParser()
    offline.add_arguments(parser)
    out = tmp_path / "out"
    args = parser.parse_args([str(tumvi), "--out", str(out), "--scale", "scene_depth"])
    assert offline.run(args) == 1  # noise frames: no map, but no crash and a result
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["camera_kind"] == "tumvi" and metrics["frames"] == 4
    assert metrics["start_procedure"]["scenario"] is None
