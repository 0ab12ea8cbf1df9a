"""A camera model whose ``width`` x ``height`` is not the images' is refused (issue "Hardening" 7).

Before, ``nanoflie slam`` took such a model and ran the SLAM with another sensor's intrinsics
on the frames. Now it exits 2 before the first frame, naming the camera file, the key that
holds the size and both sizes; a frame of another size in the middle of a sequence is named
when it is reached.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from nanoflie.commands.cli import main
from nanoflie.core.geometry.camera_models import FovCamera
from nanoflie.core.geometry.camera_yaml import save_camera_yaml

pytestmark = pytest.mark.system

T0 = 1_000_000_000
SIZE = (48, 64)  # rows, cols of the frames on disk


def _dataset(root, yaml_text: str | None, sizes: list[tuple[int, int]]) -> str:
    """A small EuRoC-layout folder: one random frame per entry of ``sizes``, an IMU at rest."""
    mav = root / "mav0"
    (mav / "cam0/data").mkdir(parents=True)
    rng = np.random.default_rng(3)
    rows = ["#timestamp [ns],filename"]
    for k, shape in enumerate(sizes):
        stamp = T0 + k * 50_000_000
        cv2.imwrite(str(mav / f"cam0/data/{stamp}.png"), rng.integers(0, 255, shape, np.uint8))
        rows.append(f"{stamp},{stamp}.png")
    (mav / "cam0/data.csv").write_text("\n".join(rows) + "\n")
    if yaml_text is not None:
        (mav / "cam0/sensor.yaml").write_text(yaml_text)
    (mav / "imu0").mkdir()
    imu = [f"{T0 - 100_000_000 + k * 5_000_000},0,0,0,0,0,9.81" for k in range(80)]
    (mav / "imu0/data.csv").write_text("#timestamp,wx,wy,wz,ax,ay,az\n" + "\n".join(imu) + "\n")
    return str(root)


def _euroc_yaml(width: int, height: int) -> str:
    """A EuRoC ``sensor.yaml`` (MH_01's cam0 intrinsics) with the given resolution."""
    return ("%YAML:1.0\nsensor_type: camera\nrate_hz: 20\n"
            f"resolution: [{width}, {height}]\ncamera_model: pinhole\n"
            "intrinsics: [458.654, 457.296, 367.215, 248.375]\n"
            "distortion_model: radial-tangential\n"
            "distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n")


def _own_yaml(path, width: int, height: int) -> str:
    save_camera_yaml(path, FovCamera(width, height, 40.0, 40.0, width / 2, height / 2, 0.9))
    return str(path)


def _camchain(path, width: int, height: int) -> str:
    block = {"camera_model": "pinhole", "distortion_model": "equidistant",
             "intrinsics": [40.0, 40.0, 32.0, 24.0], "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
             "resolution": [width, height]}
    path.write_text(yaml.safe_dump({"cam0": block}))
    return str(path)


def _refused(argv: list[str], capsys, *expect: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for text in expect:
        assert text in err, (text, err)
    return err


@pytest.mark.parametrize("width, height", [(752, 480), (64, 47), (65, 48)])
def test_euroc_sensor_yaml_of_another_size_is_refused(tmp_path, capsys, width, height) -> None:
    ds = _dataset(tmp_path / "d", _euroc_yaml(width, height), [SIZE] * 3)
    _refused(["slam", ds, "--out", str(tmp_path / "o")], capsys,
             "sensor.yaml", "key 'resolution'", f"{width}x{height}", "64x48")
    assert not (tmp_path / "o").exists()


def test_camera_argument_of_another_size_is_refused(tmp_path, capsys) -> None:
    ds = _dataset(tmp_path / "d", None, [SIZE] * 3)
    own = _own_yaml(tmp_path / "own.yaml", 720, 576)
    _refused(["slam", ds, "--camera", own, "--out", str(tmp_path / "o")], capsys,
             "own.yaml", "key 'width/height'", "720x576", "64x48")
    chain = _camchain(tmp_path / "camchain.yaml", 512, 512)
    _refused(["slam", ds, "--camera", chain, "--out", str(tmp_path / "o")], capsys,
             "camchain.yaml", "key 'cam0.resolution'", "512x512", "64x48")
    assert not (tmp_path / "o").exists()


def test_a_frame_of_another_size_mid_sequence_is_named(tmp_path, capsys) -> None:
    ds = _dataset(tmp_path / "d", None, [SIZE, SIZE, (48, 72), SIZE])
    own = _own_yaml(tmp_path / "own.yaml", 64, 48)
    err = _refused(["slam", ds, "--camera", own, "--out", str(tmp_path / "o")], capsys,
                   "own.yaml", "72x48", f"{T0 + 100_000_000}.png")
    assert "64x48 px" in err


def test_a_matching_camera_is_accepted(tmp_path, capsys) -> None:
    ds = _dataset(tmp_path / "d", None, [SIZE] * 4)
    own = _own_yaml(tmp_path / "own.yaml", 64, 48)
    code = main(["slam", ds, "--camera", own, "--out", str(tmp_path / "o")])
    assert code in (0, 1)  # random frames give no pose (1), but the run is not refused
    assert (tmp_path / "o/metrics.json").is_file()
