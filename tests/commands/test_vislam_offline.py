"""``nanoflie slam`` on a EuRoC-layout folder written from a rendered sequence."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest
import yaml

import nanoflie.commands.slam as offline
from nanoflie.analysis.trajectory import EurocState, Trajectory, read_tum, write_euroc_groundtruth
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.camera_yaml import save_camera_yaml
from nanoflie.estimation.vislam.options import R_CtoB_FORWARD
from nanoflie.sim.vislam_scene import SequenceOptions, render_sequence

pytestmark = pytest.mark.system


def _write_dataset(root, seq) -> None:
    mav = root / "mav0"
    (mav / "cam0/data").mkdir(parents=True)
    rows = ["#timestamp [ns],filename"]
    for f in seq.frames:
        stamp = int(round(f.t_capture * 1e9))
        cv2.imwrite(str(mav / "cam0/data" / f"{stamp}.png"), f.image)
        rows.append(f"{stamp},{stamp}.png")
    (mav / "cam0/data.csv").write_text("\n".join(rows) + "\n")
    save_camera_yaml(mav / "cam0/sensor.yaml", seq.camera)
    T = np.eye(4)
    T[:3, :3] = np.array(R_CtoB_FORWARD)
    T[:3, 3] = seq.p_CinB
    (mav / "cam0/T_BS.yaml").write_text(yaml.safe_dump(
        {"T_BS": {"rows": 4, "cols": 4, "data": [float(x) for x in T.ravel()]}}))
    (mav / "attitude0").mkdir()
    att = ["#timestamp [ns],qw,qx,qy,qz,roll,pitch,yaw"]
    for a in seq.attitudes:
        att.append(",".join([str(int(round(a.t * 1e9)))] + [f"{x:.9f}" for x in a.q_WtoB_wxyz]
                            + ["0", "0", "0"]))
    (mav / "attitude0/data.csv").write_text("\n".join(att) + "\n")
    t = np.arange(0.0, seq.options.duration_s + 0.2, 0.005)
    from nanoflie.sim.vislam_scene import pose_at

    p = np.array([pose_at(x, seq.options)[0] for x in t])
    q = np.array([pose_at(x, seq.options)[1] for x in t])
    n = len(t)
    state = EurocState(Trajectory(t, p, q), np.zeros((n, 3)), np.zeros((n, 3)),
                       np.zeros((n, 3)), np.rint(t * 1e9).astype(np.int64))
    (mav / "state_groundtruth_estimate0").mkdir()
    write_euroc_groundtruth(mav / "state_groundtruth_estimate0/data.csv", state)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("euroc")
    opts = SequenceOptions(duration_s=3.6, hold_s=0.3, lift_s=1.0, speed=3.0)
    _write_dataset(root, render_sequence(seed=11, options=opts))
    return root


def _args(dataset, out, **kw) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    offline.add_arguments(parser)
    argv = [str(dataset), "--out", str(out)]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return parser.parse_args(argv)


def test_slam_writes_estimate_and_metrics(dataset, tmp_path) -> None:
    out = tmp_path / "out"
    assert offline.run(_args(dataset, out, scale="scene_depth")) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    est = read_tum(out / "estimate.tum")
    assert metrics["poses"] == len(est.t) > 30
    assert (out / "ground_truth.tum").exists()
    assert metrics["ate_sim3"]["rmse_cm"] < 3.0
    assert metrics["ate_sim3"]["rmse_cm"] <= metrics["ate_se3"]["rmse_cm"] + 1e-9
    assert metrics["slam"]["corrupt"] >= 0 and metrics["scale_method"] == "scene_depth"


def test_baro_scale_without_a_barometer_is_an_error(dataset, tmp_path) -> None:
    with pytest.raises(ScenarioError, match="baro0"):
        offline.run(_args(dataset, tmp_path, scale="baro"))
