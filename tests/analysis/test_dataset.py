"""The EuRoC loader on a synthetic sequence laid out exactly like a real EuRoC one."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from euroc_samples import EUROC_CAM0_YAML

from nanoflie.analysis.dataset import load_euroc
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.camera_models import PinholeRadtanCamera

pytestmark = pytest.mark.unit

IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
             "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
             "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
             "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")
T0 = 1403636579763555584


def _euroc_folder(root: Path, rng: np.random.Generator) -> dict:
    mav = root / "mav0"
    (mav / "cam0/data").mkdir(parents=True)
    stamps = [T0 + i * 50_000_000 for i in range(5)]
    lines = ["#timestamp [ns],filename"]
    for t in stamps:
        cv2.imwrite(str(mav / f"cam0/data/{t}.png"), rng.integers(0, 255, (48, 75), np.uint8))
        lines.append(f"{t},{t}.png")
    (mav / "cam0/data.csv").write_text("\r\n".join(lines) + "\r\n")  # EuRoC files use CRLF
    (mav / "cam0/sensor.yaml").write_text(EUROC_CAM0_YAML)
    (mav / "imu0").mkdir()
    imu = rng.standard_normal((40, 6))
    imu_t = [T0 + i * 5_000_000 for i in range(40)]
    rows = [IMU_HEADER] + [",".join([str(t)] + [repr(float(v)) for v in r])
                           for t, r in zip(imu_t, imu, strict=True)]
    (mav / "imu0/data.csv").write_text("\n".join(rows) + "\n")
    (mav / "state_groundtruth_estimate0").mkdir()
    gt = rng.standard_normal((20, 16))
    gt[:, 3:7] /= np.linalg.norm(gt[:, 3:7], axis=1, keepdims=True)
    gt_t = [T0 + i * 5_000_000 for i in range(20)]
    rows = [GT_HEADER] + [",".join([str(t)] + [repr(float(v)) for v in r])
                          for t, r in zip(gt_t, gt, strict=True)]
    (mav / "state_groundtruth_estimate0/data.csv").write_text("\n".join(rows) + "\n")
    (mav / "leica0").mkdir()  # other EuRoC sensors are ignored
    return {"stamps": stamps, "imu": imu, "imu_t": imu_t, "gt": gt, "gt_t": gt_t}


def test_a_real_euroc_layout_loads(tmp_path: Path) -> None:
    ref = _euroc_folder(tmp_path, np.random.default_rng(0))
    for where in (tmp_path, tmp_path / "mav0"):
        ds = load_euroc(where)
        assert ds.root == tmp_path / "mav0"
        assert [t for t, _ in ds.cam0.frames] == ref["stamps"]
        assert all(p.exists() and p.name == f"{t}.png" for t, p in ds.cam0.frames)
        assert ds.cam0.t_ns.dtype == np.int64 and int(ds.cam0.t_ns[0]) == T0  # ns exact
        assert np.array_equal(ds.imu.t_ns, ref["imu_t"])
        assert np.allclose(ds.imu.gyro_B_rad_s, ref["imu"][:, :3], rtol=0, atol=0)
        assert np.allclose(ds.imu.acc_B_m_s2, ref["imu"][:, 3:], rtol=0, atol=0)
        assert np.array_equal(ds.groundtruth.t_ns, ref["gt_t"])
        assert np.allclose(ds.groundtruth.traj.p, ref["gt"][:, :3])
        assert np.allclose(ds.groundtruth.traj.q_wxyz, ref["gt"][:, 3:7])
        assert ds.baro is None and ds.baro_ref is None and ds.attitude is None
        assert ds.depth is None
    cam = ds.camera()
    assert isinstance(cam, PinholeRadtanCamera)
    assert (cam.width, cam.height) == (752, 480)
    assert cam.fx == pytest.approx(458.654) and cam.k1 == pytest.approx(-0.28340811)
    assert ds.cam0_T_BS[0, 3] == pytest.approx(-0.0216401454975)
    assert np.allclose(ds.cam0_T_BS[3], [0, 0, 0, 1])


def test_malformed_files_name_the_file_and_line(tmp_path: Path) -> None:
    _euroc_folder(tmp_path, np.random.default_rng(1))
    imu = tmp_path / "mav0/imu0/data.csv"
    lines = imu.read_text().splitlines()
    lines[3] = lines[3].rsplit(",", 1)[0]  # a short row
    imu.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match=r"imu0/data.csv.*line 4: expected 7"):
        load_euroc(tmp_path)
    lines[3] = "12x," + lines[4].split(",", 1)[1]
    imu.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match="line 4: timestamp '12x'"):
        load_euroc(tmp_path)
    imu.unlink()
    (tmp_path / "mav0/cam0/data" / f"{T0}.png").unlink()
    assert load_euroc(tmp_path).cam0.missing == 1  # skipped with a warning, not refused
    with pytest.raises(ScenarioError, match="no such dataset"):
        load_euroc(tmp_path / "nowhere")
