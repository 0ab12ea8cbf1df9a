"""VideoCaptureSource on a small video file written in the test."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from nanoflie.core.errors import FrameError
from nanoflie.hardware.camera import VideoCaptureOptions, VideoCaptureSource

pytestmark = pytest.mark.unit

W, H, N = 64, 48, 12


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    assert writer.isOpened()
    for i in range(N):
        img = np.full((H, W, 3), 10 + 20 * i, np.uint8)  # brightness encodes the index
        writer.write(img)
    writer.release()
    return path


def test_file_frames_in_order_with_lagged_capture_stamps(video):
    opts = VideoCaptureOptions(input_lag_s=0.021)
    with VideoCaptureSource(str(video), opts) as src:
        frames = list(src)
    assert len(frames) == N and src.exhausted
    t_rx = np.array([f.t_receive for f in frames])
    assert np.all(np.diff(t_rx) > 0)
    assert np.allclose([f.t_receive - f.t_capture for f in frames], 0.021)
    assert [f.seq for f in frames] == list(range(N))
    assert frames[0].image.shape == (H, W) and frames[0].image.dtype == np.uint8
    brightness = [float(f.image.mean()) for f in frames]
    assert np.allclose(brightness, [10 + 20 * i for i in range(N)], atol=4)
    assert all(f.interlaced for f in frames)


def test_frames_port_drains_without_drops_for_a_file(video):
    src = VideoCaptureSource(str(video), VideoCaptureOptions(grayscale=False, queue_size=2))
    got = []
    try:
        for _ in range(500):
            got += src.frames()
            if src.exhausted:
                break
            time.sleep(0.002)
    finally:
        src.close()
    assert len(got) == N and got[0].image.shape == (H, W, 3)
    assert np.all(np.diff([f.t_capture for f in got]) > 0)


def test_unopenable_source_says_what_to_check(tmp_path):
    with pytest.raises(FrameError, match="cannot open video source"):
        VideoCaptureSource(str(tmp_path / "missing.avi"))
