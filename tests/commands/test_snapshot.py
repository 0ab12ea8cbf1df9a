"""``nanoflie snapshot`` writes the sensor PNGs, and they show what they claim to."""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import cv2
import numpy as np
import pytest

from nanoflie.commands.cli import main
from nanoflie.commands.snapshot import FILES, depth_colormap

pytestmark = pytest.mark.flight


def test_snapshot_writes_the_pngs(tmp_path, capsys) -> None:
    assert main(["snapshot", "hover_mocap", "--out", str(tmp_path), "--seed", "1"]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[-1] for p in printed) == sorted(FILES)
    img = {name: cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED) for name in FILES}
    assert img["pal_frame.png"].shape == (576, 720)
    older, newer = img["pal_field_older.png"], img["pal_field_newer.png"]
    assert older.shape == newer.shape == (288, 720)
    # the vehicle yawed between the fields: they differ by more than sensor noise
    assert np.abs(older.astype(int) - newer.astype(int)).mean() > 3.0
    # the woven frame holds the older field in the even rows (before noise, within ~3 sigma)
    frame = img["pal_frame.png"].astype(int)
    inner = (slice(40, 248), slice(80, 640))
    assert np.abs(frame[0::2][inner] - older[inner]).mean() < 4.0
    assert np.abs(frame[1::2][inner] - older[inner]).mean() > np.abs(
        frame[1::2][inner] - newer[inner]).mean()
    bad = img["pal_corrupted.png"]
    assert bad.shape[:2] == (576, 720)
    assert np.abs(bad.astype(int).reshape(576, 720, -1).mean(axis=2) - frame).mean() > 5.0
    side = img["pinhole_vs_fisheye.png"]
    assert side.shape[0] == 576 and side.shape[1] > 1400 and side.ndim == 3
    depth = img["depth_colormap.png"]
    assert depth.shape == (480, 640, 3)
    black = (depth == 0).all(axis=2)
    assert 0.05 < black.mean() < 0.95  # both invalid (beyond 4 m) and valid pixels


def test_depth_colormap_marks_invalid_black_and_orders_near_to_far() -> None:
    d = np.array([[0.9, 2.0, 3.9, np.nan]], np.float32)
    bgr = depth_colormap(d, 0.8, 4.0)
    assert (bgr[0, 3] == 0).all() and (bgr[0, :3] != 0).any(axis=1).all()
    assert bgr[0, 0, 2] > bgr[0, 0, 0] and bgr[0, 2, 0] > bgr[0, 2, 2]  # near red, far blue
