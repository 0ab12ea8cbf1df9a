"""Camera calibration files: nanoflie's own schema, and EuRoC's ``sensor.yaml``.

nanoflie schema (written by :func:`save_camera_yaml`)::

    model: fov                 # fov | pinhole-radtan | equidistant
    width: 720                 # px
    height: 576                # px
    intrinsics: [fx, fy, cx, cy]   # px, OpenCV pixel centres
    omega: 0.93                # rad, model fov only
    distortion: [k1, k2, p1, p2]   # model pinhole-radtan; [k1, k2, k3, k4] for equidistant

EuRoC ``sensor.yaml`` (read only; OpenCV's ``%YAML:1.0`` first line is accepted):
``camera_model: pinhole``, ``intrinsics: [fu, fv, cu, cv]``, ``distortion_model:
radial-tangential`` (``distortion_coefficients: [k1, k2, p1, p2]``) or ``equidistant``
(Kannala-Brandt, ``[k1, k2, k3, k4]``, as TUM-VI and Kalibr write it),
``resolution: [width, height]`` and ``T_BS: {rows: 4, cols: 4, data: [16 values]}``, the pose of
the sensor in the body frame (p_B = T_BS p_S).

Kalibr ``camchain.yaml`` (read only; TUM-VI ships one): one block per camera, ``cam0:``,
``cam1:``, ... with ``camera_model: pinhole``, ``distortion_model`` (``equidistant`` or
``radtan``), ``intrinsics: [fu, fv, pu, pv]``, ``distortion_coeffs`` (4 numbers),
``resolution: [width, height]`` and ``T_cam_imu`` (4x4 nested lists, p_C = T_cam_imu p_I); the
IMU is the body, so ``T_BS`` is its inverse. :func:`load_camera_calibration` reads ``cam0``.

Anything malformed raises :class:`~nanoflie.core.errors.ScenarioError` naming the file, the key and
what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nanoflie.core.config import load_yaml, read_text_file, short_repr
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.camera_models import (
    Camera,
    EquidistantCamera,
    FovCamera,
    PinholeRadtanCamera,
)

MODELS = ("fov", "pinhole-radtan", "equidistant")
_OWN_KEYS = {
    "fov": {"model", "width", "height", "intrinsics", "omega"},
    "pinhole-radtan": {"model", "width", "height", "intrinsics", "distortion"},
    "equidistant": {"model", "width", "height", "intrinsics", "distortion"},
}
# EuRoC / Kalibr distortion_model -> the camera class taking (fx, fy, cx, cy, 4 coeffs, w, h)
_DISTORTIONS = {"radial-tangential": PinholeRadtanCamera, "equidistant": EquidistantCamera}


@dataclass(frozen=True)
class CameraCalibration:
    """A camera model plus, where the file has it, the sensor pose in the body (EuRoC T_BS)."""

    camera: Camera
    T_BS: np.ndarray | None = None  # (4, 4), p_B = T_BS @ p_S
    rate_hz: float | None = None


def save_camera_yaml(path: str | Path, cam: Camera) -> None:
    """Write ``cam`` in nanoflie's schema (see the module docstring)."""
    if isinstance(cam, FovCamera):
        doc: dict[str, Any] = {
            "model": "fov",
            "width": int(cam.width),
            "height": int(cam.height),
            "intrinsics": [float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)],
            "omega": float(cam.omega),
        }
    elif isinstance(cam, PinholeRadtanCamera):
        doc = {
            "model": "pinhole-radtan",
            "width": int(cam.width),
            "height": int(cam.height),
            "intrinsics": [float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)],
            "distortion": [float(cam.k1), float(cam.k2), float(cam.p1), float(cam.p2)],
        }
    elif isinstance(cam, EquidistantCamera):
        doc = {
            "model": "equidistant",
            "width": int(cam.width),
            "height": int(cam.height),
            "intrinsics": [float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)],
            "distortion": [float(cam.k1), float(cam.k2), float(cam.k3), float(cam.k4)],
        }
    else:
        raise TypeError(f"cannot save a {type(cam).__name__}; allowed: FovCamera, "
                        "PinholeRadtanCamera, EquidistantCamera")
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))


def load_camera_yaml(path: str | Path) -> Camera:
    """Read a camera model from nanoflie's schema or from EuRoC's ``sensor.yaml``."""
    return load_camera_calibration(path).camera


def load_camera_calibration(path: str | Path) -> CameraCalibration:
    """Like :func:`load_camera_yaml`, keeping EuRoC's ``T_BS`` and ``rate_hz`` when present."""
    file = str(path)
    text = read_text_file(path, "camera file")  # a binary or huge file is refused here
    doc = load_yaml(strip_opencv_header(text), file=file)  # no YAML aliases
    if not isinstance(doc, dict):
        raise ScenarioError("expected a mapping with 'model' (nanoflie) or 'camera_model' "
                            "(EuRoC sensor.yaml)", file=file)
    if "camera_model" in doc:
        return _load_euroc(doc, file)
    if isinstance(doc.get("cam0"), dict):
        return load_camchain_block(doc, "cam0", file)
    return CameraCalibration(camera=_load_own(doc, file))


def strip_opencv_header(text: str) -> str:
    """Drop OpenCV's ``%YAML:1.0`` directive (not valid YAML 1.1) so that PyYAML reads the rest."""
    first, sep, rest = text.partition("\n")
    if first.strip().startswith("%YAML:"):
        return rest
    return text


MAX_PIXELS = 65536  # a bound on an image side, so that a typo cannot ask for terabytes


def _finite(v) -> bool:
    """A finite int or float (not a bool, not an int too large for a float)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _numbers(doc: dict, key: str, n: int, file: str, what: str, prefix: str = "") -> list[float]:
    full_key = f"{prefix}{key}"
    if key not in doc:
        raise ScenarioError(f"missing; expected {what}", file=file, key=full_key)
    value = doc[key]
    ok = isinstance(value, (list, tuple)) and len(value) == n and all(map(_finite, value))
    if not ok:
        raise ScenarioError(f"expected {what} ({n} finite numbers), got {short_repr(value)}",
                            file=file, key=full_key)
    return [float(v) for v in value]


def _size(doc: dict, key: str, file: str) -> int:
    value = doc.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_PIXELS:
        raise ScenarioError(
            f"expected a positive integer number of pixels (at most {MAX_PIXELS}), got "
            f"{short_repr(value)}", file=file, key=key,
        )
    return value


def _load_own(doc: dict, file: str) -> Camera:
    model = doc.get("model")
    if model not in MODELS:
        raise ScenarioError(f"{short_repr(model)} is not allowed; allowed: {', '.join(MODELS)}",
                            file=file, key="model")
    unknown = sorted(set(doc) - _OWN_KEYS[model], key=str)  # keys may be ints or null
    if unknown:
        raise ScenarioError(f"unknown key for model {model}; allowed: "
                            f"{', '.join(sorted(_OWN_KEYS[model]))}", file=file,
                            key=str(unknown[0]))
    width, height = _size(doc, "width", file), _size(doc, "height", file)
    fx, fy, cx, cy = _numbers(doc, "intrinsics", 4, file, "[fx, fy, cx, cy] in px")
    if fx <= 0 or fy <= 0:
        raise ScenarioError(f"focal lengths must be positive, got fx={fx}, fy={fy}", file=file,
                            key="intrinsics")
    if model == "fov":
        omega = doc.get("omega")
        if isinstance(omega, bool) or not isinstance(omega, (int, float)) or not (
                0.0 <= omega < math.pi):
            raise ScenarioError(f"expected omega in rad, 0 <= omega < pi, got {short_repr(omega)}",
                                file=file, key="omega")
        return FovCamera(width, height, fx, fy, cx, cy, float(omega))
    if model == "equidistant":
        coeffs = _numbers(doc, "distortion", 4, file, "[k1, k2, k3, k4]")
        return EquidistantCamera(fx, fy, cx, cy, *coeffs, width, height)
    k1, k2, p1, p2 = _numbers(doc, "distortion", 4, file, "[k1, k2, p1, p2]")
    return PinholeRadtanCamera(fx, fy, cx, cy, k1, k2, p1, p2, width, height)


def _load_euroc(doc: dict, file: str) -> CameraCalibration:
    if doc["camera_model"] != "pinhole":
        raise ScenarioError(f"{short_repr(doc['camera_model'])} is not supported; allowed: pinhole",
                            file=file, key="camera_model")
    dist_model = doc.get("distortion_model")
    if not isinstance(dist_model, str) or dist_model not in _DISTORTIONS:
        raise ScenarioError(f"{short_repr(dist_model)} is not supported; allowed: "
                            f"{', '.join(_DISTORTIONS)}", file=file, key="distortion_model")
    fx, fy, cx, cy = _numbers(doc, "intrinsics", 4, file, "[fu, fv, cu, cv] in px")
    what = "[k1, k2, p1, p2]" if dist_model == "radial-tangential" else "[k1, k2, k3, k4]"
    coeffs = _numbers(doc, "distortion_coefficients", 4, file, what)
    width, height = _numbers(doc, "resolution", 2, file, "[width, height] in px")
    if not (width.is_integer() and height.is_integer() and width > 0 and height > 0):
        raise ScenarioError(f"expected positive integers, got {short_repr(doc['resolution'])}",
                            file=file, key="resolution")
    if fx <= 0 or fy <= 0:
        raise ScenarioError(f"focal lengths must be positive, got fu={fx}, fv={fy}", file=file,
                            key="intrinsics")
    camera = _DISTORTIONS[dist_model](fx, fy, cx, cy, *coeffs, int(width), int(height))
    T_BS = None
    if "T_BS" in doc:
        t = doc["T_BS"]
        if not isinstance(t, dict) or t.get("rows") != 4 or t.get("cols") != 4:
            raise ScenarioError("expected {rows: 4, cols: 4, data: [16 numbers]}", file=file,
                                key="T_BS")
        data = _numbers(t, "data", 16, file, "the 4x4 matrix row by row", "T_BS.")
        T_BS = np.array(data).reshape(4, 4)
        if not np.allclose(T_BS[3], [0, 0, 0, 1]):
            raise ScenarioError(f"the last row must be [0, 0, 0, 1], got {T_BS[3].tolist()}",
                                file=file, key="T_BS.data")
    rate = doc.get("rate_hz")
    rate_hz = float(rate) if _finite(rate) else None
    return CameraCalibration(camera=camera, T_BS=T_BS, rate_hz=rate_hz)


_KALIBR_DISTORTIONS = {"equidistant": "equidistant", "radtan": "radial-tangential",
                       "radial-tangential": "radial-tangential"}


def load_camchain_block(doc: dict, cam: str, file: str) -> CameraCalibration:
    """Camera ``cam`` of a Kalibr ``camchain.yaml`` (parsed into ``doc``), with its T_BS."""
    block = doc.get(cam)
    if not isinstance(block, dict):
        raise ScenarioError(f"no camera block {cam!r}; expected Kalibr's camchain.yaml with "
                            "cam0:, cam1:, ...", file=file, key=cam)
    dist = block.get("distortion_model")
    if dist not in _KALIBR_DISTORTIONS:
        raise ScenarioError(f"{short_repr(dist)} is not supported; allowed: equidistant, "
                            "radtan", file=file, key=f"{cam}.distortion_model")
    euroc = {"camera_model": block.get("camera_model"),
             "distortion_model": _KALIBR_DISTORTIONS[dist],
             "intrinsics": block.get("intrinsics"),
             "distortion_coefficients": block.get("distortion_coeffs"),
             "resolution": block.get("resolution")}
    if "intrinsics" not in block or "distortion_coeffs" not in block:
        missing = "intrinsics" if "intrinsics" not in block else "distortion_coeffs"
        raise ScenarioError("missing", file=file, key=f"{cam}.{missing}")
    camera = _load_euroc(euroc, file).camera
    T_BS = None
    if "T_cam_imu" in block:
        rows = block["T_cam_imu"]
        flat = [v for r in rows for v in r] if isinstance(rows, list) and all(
            isinstance(r, list) for r in rows) else None
        data = _numbers({"T_cam_imu": flat}, "T_cam_imu", 16, file,
                        "4 rows of 4 numbers", f"{cam}.") if flat is not None else None
        if data is None or len(rows) != 4:
            raise ScenarioError(f"expected 4 rows of 4 numbers, got {short_repr(rows)}",
                                file=file, key=f"{cam}.T_cam_imu")
        T = np.array(data).reshape(4, 4)
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ScenarioError(f"the last row must be [0, 0, 0, 1], got {T[3].tolist()}",
                                file=file, key=f"{cam}.T_cam_imu")
        R, t = T[:3, :3], T[:3, 3]
        T_BS = np.eye(4)
        T_BS[:3, :3] = R.T
        T_BS[:3, 3] = -R.T @ t
    return CameraCalibration(camera=camera, T_BS=T_BS)


def size_key(path: str | Path) -> str:
    """The key that holds the image size in the camera file at ``path`` (nanoflie's
    schema: ``width/height``), ``resolution`` (EuRoC ``sensor.yaml``) or ``cam0.resolution``
    (Kalibr)."""
    doc = load_yaml(strip_opencv_header(read_text_file(path, "camera file")), file=str(path))
    if isinstance(doc, dict) and "camera_model" in doc:
        return "resolution"
    if isinstance(doc, dict) and isinstance(doc.get("cam0"), dict):
        return "cam0.resolution"
    return "width/height"


def check_image_size(camera: Camera, shape: tuple[int, ...], camera_file: str | Path,
                     image: str | Path) -> None:
    """Refuse a camera model whose ``width`` x ``height`` differs from an image's ``shape``
    (rows, cols[, channels]): its intrinsics would be those of another sensor."""
    height, width = int(shape[0]), int(shape[1])
    if (camera.width, camera.height) == (width, height):
        return
    raise ScenarioError(
        f"the camera is {camera.width}x{camera.height} px (width x height) but the images are "
        f"{width}x{height} (e.g. {image}); allowed: the camera model of the sensor that took "
        "these images", file=str(camera_file), key=size_key(camera_file))
