"""A recording of ``nanoflie record`` rewritten in the TUM-VI layout (``record --layout tumvi``).

TUM-VI (Schubert et al., IROS 2018) publishes its sequences in a EuRoC-like ``mav0/`` with
512x512 fisheye cameras in the equidistant (Kannala-Brandt) model, Kalibr's ``camchain.yaml``
for the calibration (no ``cam0/sensor.yaml``), ``imu0/`` and the motion-capture pose in
``mocap0/data.csv``; there is no barometer and no onboard attitude. :func:`to_tumvi` turns a
finished EuRoC-layout recording into that:

* each ``cam0`` frame is de-interlaced (the newer field, as the SLAM's preprocessing does) and
  resampled from the PAL FOV model into a 512x512 equidistant camera with the same centre and
  axes (:func:`tumvi_camera`: the image circle fills the square's height; corners outside the
  PAL field and the airframe's occlusion rectangles are black);
* ``mav0/camchain.yaml`` gets ``cam0`` (``T_cam_imu``, the inverse of the recording's T_BS);
* ``mocap0/data.csv`` gets the ground truth pose (timestamp, p xyz, q wxyz);
* ``cam0/sensor.yaml``, ``cam0/T_BS.yaml``, ``cam0/video.avi``,
  ``state_groundtruth_estimate0/``, ``baro0/``, ``baro_ref0/`` and ``attitude0/`` are removed.

``recording.yaml`` and ``scenario.yaml`` stay: they are nanoflie's (``nanoflie slam`` replays
the start procedure from the latter; with no barometer its scale comes from the IMU).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from nanoflie.core.geometry.camera_models import EquidistantCamera, FovCamera

TUMVI_SIZE = 512
# TUM-VI's cam0 distortion is of this size (its camchain.yaml); a mild, non-zero KB4 lens
TUMVI_K = (0.0035, 0.0007, -0.002, 0.0002)
_REMOVED = ("cam0/sensor.yaml", "cam0/T_BS.yaml", "cam0/video.avi", "cam0/timing.csv")
_REMOVED_DIRS = ("state_groundtruth_estimate0", "baro0", "baro_ref0", "attitude0")


def tumvi_camera(pal: FovCamera, size: int = TUMVI_SIZE, margin_deg: float = 1.0
                 ) -> EquidistantCamera:
    """A ``size`` x ``size`` equidistant camera whose image circle (the largest circle about
    the centre) sees what the PAL camera sees at the middle of its shorter half-axis."""
    top = pal.unproject(np.array([[pal.cx, 0.0]]))[0]  # the PAL field's top edge, mid-width
    theta = math.acos(float(np.clip(top[2], -1.0, 1.0))) - math.radians(margin_deg)
    cam = EquidistantCamera(1.0, 1.0, 0.0, 0.0, *TUMVI_K, size, size)
    f = (size / 2.0) / float(cam.distort_theta(np.float64(theta)))
    c = (size - 1) / 2.0
    return EquidistantCamera(f, f, c, c, *TUMVI_K, size, size)


def resample_maps(pal: FovCamera, kb: EquidistantCamera, occlusion=()) -> tuple[np.ndarray,
                                                                                np.ndarray]:
    """cv2.remap maps (float32) from the KB4 image into the PAL image; -1 where the KB4 pixel
    sees nothing of the PAL frame (outside its field or on an occlusion rectangle)."""
    u, v = np.meshgrid(np.arange(kb.width, dtype=float), np.arange(kb.height, dtype=float))
    bearings = kb.unproject(np.stack([u.ravel(), v.ravel()], axis=1))
    ok = np.isfinite(bearings).all(axis=1)
    uv = np.full((len(bearings), 2), -1.0)
    proj, valid = pal.project(np.where(ok[:, None], bearings, [0.0, 0.0, 1.0]))
    valid &= ok
    for x0, y0, x1, y1 in occlusion:  # the airframe in view (fractions of the PAL frame)
        inside = ((proj[:, 0] >= x0 * pal.width) & (proj[:, 0] < x1 * pal.width)
                  & (proj[:, 1] >= y0 * pal.height) & (proj[:, 1] < y1 * pal.height))
        valid &= ~inside
    uv[valid] = proj[valid]
    shape = (kb.height, kb.width)
    return (uv[:, 0].reshape(shape).astype(np.float32),
            uv[:, 1].reshape(shape).astype(np.float32))


def camchain_doc(kb: EquidistantCamera, T_BS: np.ndarray, rate_hz: float | None) -> dict:
    """Kalibr's camchain.yaml with one camera (``T_cam_imu`` = T_BS inverted: p_C = T p_I)."""
    R, t = T_BS[:3, :3], T_BS[:3, 3]
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ t
    block = {"T_cam_imu": T.tolist(), "camera_model": "pinhole",
             "distortion_coeffs": [float(kb.k1), float(kb.k2), float(kb.k3), float(kb.k4)],
             "distortion_model": "equidistant",
             "intrinsics": [float(kb.fx), float(kb.fy), float(kb.cx), float(kb.cy)],
             "resolution": [int(kb.width), int(kb.height)], "rostopic": "/cam0/image_raw"}
    if rate_hz is not None:
        block["rate_hz"] = float(rate_hz)
    return {"cam0": block}


def _write_mocap(root: Path, gt) -> int:
    """mocap0/data.csv from the recording's ground truth (an EurocState); the rows."""
    lines = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
             "q_RS_y [],q_RS_z []"]
    for stamp, p, q in zip(gt.t_ns, gt.traj.p, gt.traj.q_wxyz, strict=True):
        lines.append(",".join([str(int(stamp)), *(repr(float(x)) for x in (*p, *q))]))
    (root / "mocap0").mkdir(exist_ok=True)
    (root / "mocap0/data.csv").write_text("\n".join(lines) + "\n")
    return len(gt.t_ns)


def to_tumvi(root: str | Path, older_field: int = 0) -> dict:
    """Rewrite the EuRoC-layout recording under ``root`` (its ``mav0/``) in the TUM-VI layout
    (module docstring). Returns the counts: frames resampled, mocap rows."""
    import cv2
    import yaml

    from nanoflie.analysis.dataset import load_euroc
    from nanoflie.estimation.vislam.options import PreprocessOptions
    from nanoflie.estimation.vislam.preprocess import deinterlace

    root = Path(root)
    ds = load_euroc(root)
    pal, T_BS = ds.camera(), ds.cam0_T_BS
    if not isinstance(pal, FovCamera) or T_BS is None:
        raise ValueError(f"{root}: expected nanoflie's PAL (FOV) cam0 with its T_BS")
    kb = tumvi_camera(pal)
    map_u, map_v = resample_maps(pal, kb, PreprocessOptions().occlusion)
    frames = 0
    for _, path in ds.cam0.frames:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        image = deinterlace(image, "bilinear", older_field)
        out = cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0)
        cv2.imwrite(str(path), out)
        frames += 1
    rate = None
    if (root / "cam0/T_BS.yaml").is_file():
        rate = yaml.safe_load((root / "cam0/T_BS.yaml").read_text()).get("rate_hz")
    (root / "camchain.yaml").write_text(yaml.safe_dump(camchain_doc(kb, T_BS, rate),
                                                       sort_keys=False))
    rows = _write_mocap(root, ds.groundtruth)
    for name in _REMOVED:
        if (root / name).is_file():
            (root / name).unlink()
    for name in _REMOVED_DIRS:
        if (root / name).is_dir():
            shutil.rmtree(root / name)
    return {"frames": frames, "mocap": rows}
