"""Camera models: FOV fisheye and pinhole-radtan, and their YAML files."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from euroc_samples import EUROC_CAM0_YAML
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.camera_models import (
    Camera,
    FovCamera,
    LensSpec,
    PinholeRadtanCamera,
    fov_distort_radius,
    fov_omega_matching,
    fov_undistort_radius,
    incidence_angle_deg,
    pal_fisheye_default,
)
from nanoflie.core.geometry.camera_yaml import (
    load_camera_calibration,
    load_camera_yaml,
    save_camera_yaml,
)

pytestmark = pytest.mark.unit

EUROC = PinholeRadtanCamera(
    fx=458.654, fy=457.296, cx=367.215, cy=248.375,
    k1=-0.28340811, k2=0.07395907, p1=0.00019359, p2=1.76187114e-05, width=752, height=480,
)
OMEGAS = st.sampled_from([0.0, 1e-9, 1e-5, 0.3, 0.93, 1.0, 1.6, 2.2])


def fov_cam(omega: float) -> FovCamera:
    return FovCamera(720, 576, 352.0, 350.0, 359.5, 287.5, omega)


# --- FOV model ---------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(u=st.floats(-0.49, 719.49), v=st.floats(-0.49, 575.49), omega=OMEGAS)
def test_fov_project_unproject_round_trip_px(u: float, v: float, omega: float) -> None:
    cam = fov_cam(omega)
    uv = np.array([[u, v]])
    bearing = cam.unproject(uv)
    assert np.isclose(np.linalg.norm(bearing), 1.0, atol=1e-12)
    uv2, valid = cam.project(bearing)
    assert valid[0]
    assert np.abs(uv2 - uv).max() < 1e-9


@settings(max_examples=200, deadline=None)
@given(
    theta=st.floats(0.0, 1.35), azimuth=st.floats(-math.pi, math.pi),
    depth=st.floats(0.05, 50.0), omega=OMEGAS,
)
def test_fov_unproject_project_round_trip_bearing(theta, azimuth, depth, omega) -> None:
    cam = FovCamera(4000, 4000, 300.0, 300.0, 1999.5, 1999.5, omega)  # big sensor: no clipping
    bearing = np.array([[math.sin(theta) * math.cos(azimuth), math.sin(theta) * math.sin(azimuth),
                         math.cos(theta)]])
    uv, valid = cam.project(depth * bearing)
    assert valid[0]
    assert np.abs(cam.unproject(uv) - bearing).max() < 1e-9


def test_fov_known_answers() -> None:
    # omega = pi/2: tan(omega/2) = 1, so r_u = 0.5 -> atan(1) / (pi/2) = 0.5
    cam = FovCamera(1000, 1000, 100.0, 100.0, 0.0, 0.0, math.pi / 2)
    uv, _ = cam.project(np.array([[0.5, 0.0, 1.0], [0.0, 1.0, 2.0]]))
    assert np.allclose(uv, [[50.0, 0.0], [0.0, 50.0]], atol=1e-12)
    # omega = 2 pi / 3: tan(pi/3) = sqrt 3, r_u = 1/(2 sqrt 3) -> (pi/4) / (2 pi/3) = 3/8
    cam = FovCamera(1000, 1000, 80.0, 80.0, 10.0, 20.0, 2 * math.pi / 3)
    uv, _ = cam.project(np.array([[0.0, -1.0 / (2 * math.sqrt(3)), 1.0]]))
    assert np.allclose(uv, [[10.0, 20.0 - 80.0 * 3.0 / 8.0]], atol=1e-12)
    # the principal point looks down the optical axis
    assert np.allclose(fov_cam(0.93).unproject(np.array([[359.5, 287.5]])), [[0, 0, 1]])


def test_fov_radius_functions_are_inverse_and_pinhole_at_zero_omega() -> None:
    r = np.array([0.0, 1e-12, 1e-6, 0.1, 1.0, 3.0])
    for omega in (0.0, 1e-8, 0.5, 0.93):
        assert np.allclose(fov_undistort_radius(fov_distort_radius(r, omega), omega), r,
                           rtol=1e-12, atol=1e-15)
    assert np.allclose(fov_distort_radius(r, 0.0), r)
    assert np.allclose(fov_distort_radius(r, 1e-7), r, rtol=1e-12)


def test_fov_small_omega_and_small_radius_are_continuous() -> None:
    points = np.array([[1e-13, -2e-13, 1.0], [0.3, -0.2, 1.5]])
    pinhole = fov_cam(0.0).project(points)[0]
    assert np.allclose(pinhole[1], [352.0 * 0.2 + 359.5, -350.0 * 0.2 / 1.5 + 287.5])
    for omega in (1e-9, 1e-6, 1e-4 * 0.999, 1e-4 * 1.001):
        assert np.abs(fov_cam(omega).project(points)[0] - pinhole).max() < 1e-4
    # just below and above the series threshold agree
    a = fov_cam(0.93).project(np.array([[0.999e-4, 0, 1.0]]))[0]
    b = fov_cam(0.93).project(np.array([[1.001e-4, 0, 1.0]]))[0]
    assert 0 < (b - a)[0, 0] < 352.0 * 1.1 * 0.002e-4


def test_fov_validity() -> None:
    cam = fov_cam(0.93)
    pts = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, -0.1], [10.0, 0, 1.0], [0, 0, 0]])
    _, valid = cam.project(pts)
    assert valid.tolist() == [True, False, False, False, False]
    # a pinhole cannot image anything behind it; a wide FOV model images past 90 deg
    wide = FovCamera(4000, 4000, 300.0, 300.0, 1999.5, 1999.5, 2.5)
    assert wide.project(np.array([[1.0, 0.0, -0.1]]))[1][0]
    assert not fov_cam(0.0).project(np.array([[1.0, 0.0, -0.1]]))[1][0]


def test_fov_agrees_with_pycolmap() -> None:
    pycolmap = pytest.importorskip("pycolmap")
    rng = np.random.default_rng(3)
    for omega in (0.5, 0.93, 1.0):
        cam = fov_cam(omega)
        ref = pycolmap.Camera(model="FOV", width=720, height=576,
                              params=[cam.fx, cam.fy, cam.cx, cam.cy, omega])
        pts = rng.normal(size=(500, 3))
        pts[:, 2] = np.abs(pts[:, 2]) + 0.2
        uv, _ = cam.project(pts)
        assert np.abs(uv - ref.img_from_cam(pts)).max() < 1e-8
        xy = ref.cam_from_img(uv)
        bearing = np.concatenate([xy, np.ones((len(xy), 1))], 1)
        bearing /= np.linalg.norm(bearing, axis=1, keepdims=True)
        assert np.abs(cam.unproject(uv) - bearing).max() < 1e-9


def test_pal_default_matches_the_lens_sheet() -> None:
    cam = pal_fisheye_default()
    assert isinstance(cam, Camera)
    assert (cam.width, cam.height) == (720, 576)
    assert 0.93 <= cam.omega <= 1.0
    assert (cam.cx, cam.cy) == (359.5, 287.5) and cam.fx == cam.fy
    edges = cam.unproject(np.array([[-0.5, 287.5], [719.5, 287.5], [-0.5, -0.5], [719.5, 575.5]]))
    fov = 2 * incidence_angle_deg(edges)
    assert np.allclose(fov[:2], 110.0, atol=2.0)
    assert np.allclose(fov[2:], 138.0, atol=2.0)
    # the one omega that fits both figures exactly lies below the thesis range
    omega_exact = fov_omega_matching(LensSpec())
    assert 0.8 < omega_exact < 0.93


# --- pinhole radtan ----------------------------------------------------------------------------

def test_radtan_matches_cv2_project_points() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform([-1.0, -0.7, 1.0], [1.0, 0.7, 3.0], size=(300, 3))
    K = np.array([[EUROC.fx, 0, EUROC.cx], [0, EUROC.fy, EUROC.cy], [0, 0, 1]])
    dist = np.array([EUROC.k1, EUROC.k2, EUROC.p1, EUROC.p2])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    uv, _ = EUROC.project(pts)
    assert np.abs(uv - ref[:, 0, :]).max() < 1e-9


def test_radtan_known_answer() -> None:
    cam = PinholeRadtanCamera(100.0, 100.0, 50.0, 40.0, 0.1, 0.01, 0.0, 0.0, 200, 200)
    # r^2 = 1: radial = 1 + 0.1 + 0.01
    uv, valid = cam.project(np.array([[1.0, 0.0, 1.0]]))
    assert np.allclose(uv, [[50.0 + 111.0, 40.0]]) and valid[0]
    tangential = PinholeRadtanCamera(100.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.02, 200, 200)
    # x = 0.5, y = 0: x'' = 0.5 + p2 (r2 + 2 x^2) = 0.5 + 0.02 * 0.75; y'' = p1 * r2 = 0.0025
    uv, _ = tangential.project(np.array([[0.5, 0.0, 1.0]]))
    assert np.allclose(uv, [[51.5, 0.25]])


@settings(max_examples=200, deadline=None)
@given(u=st.floats(0.0, 751.0), v=st.floats(0.0, 479.0))
def test_radtan_round_trip(u: float, v: float) -> None:
    uv = np.array([[u, v]])
    uv2, valid = EUROC.project(EUROC.unproject(uv))
    assert valid[0]
    assert np.abs(uv2 - uv).max() < 1e-9


def test_radtan_validity() -> None:
    _, valid = EUROC.project(np.array([[0, 0, 1.0], [0, 0, -1.0], [5.0, 0, 1.0]]))
    assert valid.tolist() == [True, False, False]
    assert EUROC.max_radius2 == math.inf  # 1 + 3 k1 q + 5 k2 q^2 has no real root
    barrel = PinholeRadtanCamera(100.0, 100.0, 500.0, 500.0, -0.5, 0.0, 0.0, 0.0, 1000, 1000)
    assert np.isclose(barrel.max_radius2, 1.0 / 1.5)  # r (1 - 0.5 r^2) folds over at r^2 = 2/3
    _, valid = barrel.project(np.array([[0.8, 0.0, 1.0], [0.9, 0.0, 1.0]]))
    assert valid.tolist() == [True, False]


# --- YAML --------------------------------------------------------------------------------------

EUROC_YAML = EUROC_CAM0_YAML


def test_yaml_round_trip(tmp_path) -> None:
    for cam in (pal_fisheye_default(), EUROC):
        path = tmp_path / "cam.yaml"
        save_camera_yaml(path, cam)
        assert load_camera_yaml(path) == cam


def test_yaml_reads_euroc_sensor_yaml(tmp_path) -> None:
    path = tmp_path / "sensor.yaml"
    path.write_text(EUROC_YAML)
    calib = load_camera_calibration(path)
    assert calib.camera == EUROC
    assert calib.rate_hz == 20.0
    assert calib.T_BS is not None and calib.T_BS.shape == (4, 4)
    assert np.isclose(calib.T_BS[0, 3], -0.0216401454975)
    assert np.allclose(calib.T_BS[:3, :3] @ calib.T_BS[:3, :3].T, np.eye(3), atol=1e-6)


@pytest.mark.parametrize(
    ("text", "key", "allowed"),
    [
        ("model: kannala\nwidth: 1\nheight: 1\n", "model", "fov, pinhole-radtan"),
        ("model: fov\nwidth: 720\nheight: 576\nintrinsics: [1, 2, 3]\nomega: 0.9\n",
         "intrinsics", "fx, fy, cx, cy"),
        ("model: fov\nwidth: 720\nheight: 576\nintrinsics: [1, 2, 3, 4]\n", "omega", "omega"),
        ("model: fov\nwidth: -3\nheight: 576\nintrinsics: [1, 2, 3, 4]\nomega: 1\n", "width",
         "positive integer"),
        ("model: fov\nwidth: 7\nheight: 5\nintrinsics: [1, 2, 3, 4]\nomega: 1\nk1: 0\n", "k1",
         "allowed"),
        ("model: pinhole-radtan\nwidth: 7\nheight: 5\nintrinsics: [1, 2, 3, 4]\n", "distortion",
         "k1, k2, p1, p2"),
        (EUROC_YAML.replace("radial-tangential", "double-sphere"), "distortion_model",
         "radial-tangential"),
        (EUROC_YAML.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 1.0]"), "T_BS.data", "16"),
        (EUROC_YAML.replace("[752, 480]", "[752]"), "resolution", "width, height"),
    ],
)
def test_yaml_malformed_names_file_and_key(tmp_path, text: str, key: str, allowed: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_camera_yaml(path)
    assert info.value.file == str(path) and info.value.key == key
    assert str(path) in str(info.value) and allowed in str(info.value)


def test_yaml_not_yaml_or_missing(tmp_path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("model: [fov\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_camera_yaml(path)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_camera_yaml(tmp_path / "missing.yaml")
