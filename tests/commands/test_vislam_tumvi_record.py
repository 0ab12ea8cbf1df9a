"""A rendered flight written in the TUM-VI layout (``record --layout tumvi``: 512x512 KB4 fisheye,
camchain.yaml, mocap0, no barometer or attitude) and scored through ``nanoflie slam``."""

from __future__ import annotations

import json

import cv2
import pytest

from nanoflie.analysis.dataset import load_euroc
from nanoflie.commands.cli import main
from nanoflie.core.geometry.camera_models import EquidistantCamera

pytestmark = [pytest.mark.flight, pytest.mark.slow]

# vislam_eval's start procedure (first keyframe on the ground at 1.4 s, the second after the
# lift) and the start of its first 1 m step; flown on motion capture, the SLAM runs offline
DURATION_S = 12.0


@pytest.fixture(scope="module")
def tumvi(tmp_path_factory):
    root = tmp_path_factory.mktemp("tumvi_rec")
    assert main(["record", "vislam_eval", "--out", str(root / "seq"), "--duration",
                 str(DURATION_S), "--layout", "tumvi", "--quiet",
                 "--set", "pose_source.kind=mocap"]) == 0
    runs = {}
    for name, extra in (("imu", []), ("scene_depth", ["--scale", "scene_depth"])):
        out = root / name
        assert main(["slam", str(root / "seq"), "--out", str(out), *extra]) == 0
        runs[name] = json.loads((out / "metrics.json").read_text())
    return root / "seq", runs


def test_the_recording_is_in_the_tumvi_layout(tumvi) -> None:
    seq, _ = tumvi
    mav = seq / "mav0"
    assert (mav / "camchain.yaml").is_file() and (mav / "mocap0/data.csv").is_file()
    for gone in ("cam0/sensor.yaml", "state_groundtruth_estimate0", "baro0", "attitude0"):
        assert not (mav / gone).exists(), gone
    ds = load_euroc(seq)
    cam = ds.camera()
    assert isinstance(cam, EquidistantCamera) and (cam.width, cam.height) == (512, 512)
    assert ds.baro is None and ds.attitude is None and ds.groundtruth is not None
    image = cv2.imread(str(ds.cam0.paths[len(ds.cam0) // 2]), cv2.IMREAD_UNCHANGED)
    assert image.shape == (512, 512) and image.std() > 10


def test_slam_scores_the_tumvi_flight(tumvi) -> None:
    _, runs = tumvi
    for m in runs.values():
        assert m["camera_kind"] == "tumvi" and m["estimator"]["status"] == "ok"
        assert m["poses"] >= 25
        assert m["ate_sim3"]["rmse_cm"] < 5.0, m["ate_sim3"]
    # no barometer: the metric scale from the IMU's visual-inertial alignment, far closer than
    # the scene-depth guess
    imu, guess = runs["imu"], runs["scene_depth"]
    assert imu["scale_method"] == "imu" and imu["slam"]["scale"]["method"] == "imu"
    assert abs(imu["scale_error_pct"]) < 25.0
    assert abs(imu["scale_error_pct"]) < abs(guess["scale_error_pct"])
