"""The analog PAL camera through a USB digitiser (``/dev/videoN``), a video file or a URL.

:class:`VideoCaptureSource` implements the :class:`~nanoflie.ports.FrameSource` port with
OpenCV's ``VideoCapture``. A reader thread grabs frames as they come and queues them; each
frame is stamped ``t_receive`` (host clock) when ``read`` returns and ``t_capture =
t_receive - input_lag_s``, where the input lag is the digitiser chain's measured delay
(21 +/- 11 ms for uvc_camera, thesis Table 7.3; measure yours as in thesis sec. 6.3.1).

A live device drops the oldest queued frame when the consumer falls behind (the newest
frame is what the estimator wants); a file is read without drops, as fast as it is consumed.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nanoflie.config import bounded
from nanoflie.errors import FrameError
from nanoflie.messages import CameraFrame

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VideoCaptureOptions:
    width: int = bounded(720, 16, 8192, "PAL: 720 x 576")
    height: int = bounded(576, 16, 8192)
    fps: float = bounded(25.0, 1.0, 240.0, "PAL: 25 frames (50 fields) per second")
    input_lag_s: float = bounded(0.021, 0.0, 1.0, "measured capture-to-receive delay")
    interlaced: bool = True
    grayscale: bool = True
    fourcc: str = ""  # e.g. "YUYV" or "MJPG" for a V4L2 device; empty keeps the default
    queue_size: int = bounded(4, 1, 10000, "frames buffered between reader and consumer")
    open_timeout_s: float = bounded(5.0, 0.1, 60.0)


def _open_target(device_or_url: str | int) -> tuple[str | int, bool]:
    """(what to pass to VideoCapture, is_file)."""
    if isinstance(device_or_url, int):
        return device_or_url, False
    text = str(device_or_url)
    if text.isdigit():
        return int(text), False
    path = Path(text)
    return text, path.is_file()


class VideoCaptureSource:
    """Frames from a V4L2 device, a file or a stream URL, stamped on the host clock."""

    def __init__(
        self,
        device_or_url: str | int,
        options: VideoCaptureOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        import cv2

        self._cv2 = cv2
        self.options = options or VideoCaptureOptions()
        self.source = device_or_url
        self._clock = clock
        target, self.is_file = _open_target(device_or_url)
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            raise FrameError(
                f"cannot open video source {device_or_url!r}: check the device path "
                "(ls /dev/video*), that you are in the 'video' group, or the file/URL"
            )
        if not self.is_file:
            self._configure(cap)
        self._cap = cap
        self._queue: queue.Queue[CameraFrame | None] = queue.Queue(self.options.queue_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.exhausted = False
        self.read_count = 0
        self.dropped = 0

    def _configure(self, cap) -> None:
        cv2, o = self._cv2, self.options
        if o.fourcc:
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*o.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, o.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, o.height)
        cap.set(cv2.CAP_PROP_FPS, o.fps)
        got = (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if got != (o.width, o.height):
            logger.warning("video source %r gives %dx%d, asked for %dx%d", self.source,
                           int(got[0]), int(got[1]), o.width, o.height)

    # -- life cycle -----------------------------------------------------------------------
    def start(self) -> VideoCaptureSource:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="VideoCapture", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        try:  # unblock a reader waiting on a full queue
            while True:
                self._queue.get_nowait()
        except queue.Empty:
            pass
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self._cap.release()

    def __enter__(self) -> VideoCaptureSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the FrameSource port -----------------------------------------------------------
    def frames(self) -> list[CameraFrame]:
        """Frames received since the last call, oldest first (starts the reader)."""
        self.start()
        out = []
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return out
            if item is None:
                self.exhausted = True
                return out
            out.append(item)

    def __iter__(self) -> Iterator[CameraFrame]:
        """Block for each frame; ends at the end of a file or on close()."""
        self.start()
        while not self._stop.is_set():
            try:
                item = self._queue.get(timeout=self.options.open_timeout_s)
            except queue.Empty as exc:
                raise FrameError(
                    f"no frame from {self.source!r} for {self.options.open_timeout_s} s; "
                    "is the camera powered and the receiver tuned?"
                ) from exc
            if item is None:
                self.exhausted = True
                return
            yield item

    # -- the reader ------------------------------------------------------------------------
    def _run(self) -> None:
        cap, o = self._cap, self.options
        seq = 0
        while not self._stop.is_set():
            ok, image = cap.read()
            t_receive = self._clock()
            if not ok:
                if self.is_file:
                    self._put(None)
                    return
                time.sleep(0.005)
                continue
            image = self._to_output(image)
            frame = CameraFrame(t_receive - o.input_lag_s, t_receive, image, o.interlaced, seq)
            seq += 1
            self.read_count += 1
            self._put(frame)

    def _to_output(self, image: np.ndarray) -> np.ndarray:
        if self.options.grayscale and image.ndim == 3:
            return self._cv2.cvtColor(image, self._cv2.COLOR_BGR2GRAY)
        return image

    def _put(self, item: CameraFrame | None) -> None:
        if self.is_file or item is None:
            while not self._stop.is_set():
                try:
                    self._queue.put(item, timeout=0.1)
                    return
                except queue.Full:
                    continue
            return
        if self._queue.full():
            try:
                self._queue.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
        self._queue.put_nowait(item)
