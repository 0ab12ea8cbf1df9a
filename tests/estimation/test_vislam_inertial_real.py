"""The inertial part of the start in motion on real flight data: gyro bias and gravity.

Kimera-VIO's repository ships 40 s of real EuRoC V1_02 IMU (200 Hz) and ground truth, without
images (``tests/data/ForOnlineAlignment/real_data`` in MIT-SPARK/Kimera-VIO; its ground-truth
rows carry the sequence's gyro bias). Point ``NANOFLIE_KIMERA_DATA`` at that ``real_data``
folder (the one holding ``mav0/``) to run these tests; without it they skip.

The ground-truth poses stand in for the tracked (vision) poses of the SLAM: turned by a random
rotation (the SLAM frame is not gravity aligned) and shrunk by an unknown scale, every 0.1 s
over a 3 s window, as the start in motion sees its first keyframes. From them and the raw IMU,
:func:`gyro_bias_from_rotations` must find the gyro bias of the ground truth, and
:func:`align_with_gravity` the gravity direction in the SLAM frame and the scale.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from nanoflie.core.geometry.rotation import quat_to_R
from nanoflie.estimation.vislam.inertial import AlignNode, ImuBuffer
from nanoflie.estimation.vislam.motion_start import align_with_gravity, gyro_bias_from_rotations

pytestmark = pytest.mark.system

WINDOW_S, NODE_DT_S, SCALE = 3.0, 0.1, 2.5


def _data() -> Path:
    root = os.environ.get("NANOFLIE_KIMERA_DATA")
    if not root or not (Path(root) / "mav0" / "imu0" / "data.csv").is_file():
        pytest.skip("NANOFLIE_KIMERA_DATA does not name Kimera-VIO's real_data folder")
    return Path(root) / "mav0"


@pytest.fixture(scope="module")
def flight():
    mav0 = _data()
    imu = np.loadtxt(mav0 / "imu0" / "data.csv", delimiter=",", comments="#")
    gt = np.loadtxt(mav0 / "gt0" / "data.csv", delimiter=",", comments="#")
    t0 = imu[0, 0]
    buf = ImuBuffer(horizon_s=1e4)
    for row in imu:
        buf.add((row[0] - t0) * 1e-9, row[1:4], row[4:7])
    return buf, (gt[:, 0] - t0) * 1e-9, gt, float((imu[-1, 0] - t0) * 1e-9)


def _nodes(t_gt, gt, start_s: float, rng) -> tuple[list[AlignNode], np.ndarray, np.ndarray]:
    """Ground-truth poses in a randomly turned, shrunk frame; that frame's gravity; the bias."""
    q = rng.standard_normal(4)
    Q = quat_to_R(q / np.linalg.norm(q))
    keep = np.flatnonzero((t_gt >= start_s) & (t_gt <= start_s + WINDOW_S))
    picked, last = [], -math.inf
    for i in keep:
        if t_gt[i] - last >= NODE_DT_S - 1e-6:
            picked.append(i)
            last = t_gt[i]
    nodes = [AlignNode(float(t_gt[i]), Q @ quat_to_R(gt[i, 4:8]), Q @ gt[i, 1:4] / SCALE)
             for i in picked]
    return nodes, Q @ np.array([0.0, 0.0, -1.0]), gt[picked[0], 11:14]


def _windows(t_end: float) -> list[float]:
    return [float(s) for s in np.arange(2.0, t_end - WINDOW_S - 1.0, 4.0)]


def test_the_gyro_bias_comes_from_the_rotations(flight):
    buf, t_gt, gt, t_end = flight
    rng = np.random.default_rng(0)
    errors = []
    for start in _windows(t_end):
        nodes, _, bias_true = _nodes(t_gt, gt, start, rng)
        fit = gyro_bias_from_rotations(nodes, buf, np.zeros(3))
        errors.append(np.abs(fit.bias - bias_true))
        assert fit.rms_deg < 0.1 * fit.rms0_deg  # the bias explains the rotation drift
    errors = np.array(errors)
    assert len(errors) >= 8
    assert errors.max() < 0.005  # rad/s, every axis, every window (the bias is about 0.08 on z)
    assert np.median(errors) < 0.001


def test_gravity_and_scale_come_from_the_alignment(flight):
    buf, t_gt, gt, t_end = flight
    rng = np.random.default_rng(1)
    angles, scale_err = [], []
    for start in _windows(t_end):
        nodes, down_S, _ = _nodes(t_gt, gt, start, rng)
        bias = gyro_bias_from_rotations(nodes, buf, np.zeros(3)).bias
        al = align_with_gravity(nodes, buf, np.zeros(3), bias)
        g = al.gravity_S / np.linalg.norm(al.gravity_S)
        angles.append(math.degrees(math.acos(float(np.clip(g @ down_S, -1.0, 1.0)))))
        scale_err.append(abs(al.scale / SCALE - 1.0))
    assert max(angles) < 1.5  # deg: gravity found in the turned frame, every window
    assert max(scale_err) < 0.1 and float(np.median(scale_err)) < 0.04
