"""The analog PAL camera through a USB digitiser (``/dev/videoN``), a video file or a URL.

:class:`VideoCaptureSource` implements the :class:`~nanoflie.core.ports.FrameSource` port with
OpenCV's ``VideoCapture``. A reader thread grabs frames as they come and queues them; each
frame is stamped ``t_receive`` (host clock) when ``read`` returns and ``t_capture =
t_receive - input_lag_s``, where the input lag is the digitiser chain's measured delay
(21 +/- 11 ms for uvc_camera, thesis Table 7.3; measure yours as in thesis sec. 6.3.1).

A live device drops the oldest queued frame when the consumer falls behind (the newest
frame is what the estimator wants); a file is read without drops, as fast as it is consumed.

A URL (``http://...``, e.g. the ``nanoflie serve`` video stream of
:mod:`nanoflie.wire.side_streams`) is opened through FFmpeg with ``open_timeout_s`` as its open
and read timeouts and ``ffmpeg_options`` (by default a 32-byte format probe: FFmpeg otherwise
reads 5 MB, a dozen frames, before it opens, and hands them over late). A read that fails (a
corrupt frame, a stall past the timeout) is counted in ``failed_reads`` and skipped; after
``reconnect_after`` failures in a row, or the end of the stream, the URL is opened again.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import FrameError
from nanoflie.core.messages import CameraFrame

logger = logging.getLogger(__name__)

FFMPEG_OPTIONS_ENV = "OPENCV_FFMPEG_CAPTURE_OPTIONS"
_ENV_LOCK = threading.Lock()  # the variable is process-wide: set it only around one open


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
    reconnect_after: int = bounded(3, 1, 1000, "a URL: failed reads in a row before reopening")
    # a URL: OPENCV_FFMPEG_CAPTURE_OPTIONS for the open, unless that variable is set already
    ffmpeg_options: str = "probesize;32|analyzeduration;0"


def _is_url(target: str | int) -> bool:
    return isinstance(target, str) and "://" in target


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
        self._target = target
        self.is_url = _is_url(target)
        cap = self._open()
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
        self.failed_reads = 0  # reads that returned no frame (corrupt, stalled, reconnecting)
        self.reconnects = 0

    def _open(self):
        cv2 = self._cv2
        if not self.is_url:
            return cv2.VideoCapture(self._target)
        ms = int(self.options.open_timeout_s * 1000)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
        with _ENV_LOCK:
            own = FFMPEG_OPTIONS_ENV not in os.environ and bool(self.options.ffmpeg_options)
            if own:
                os.environ[FFMPEG_OPTIONS_ENV] = self.options.ffmpeg_options
            try:
                return cv2.VideoCapture(self._target, cv2.CAP_FFMPEG, params)
            finally:
                if own:
                    del os.environ[FFMPEG_OPTIONS_ENV]

    def _configure(self, cap) -> None:
        cv2, o = self._cv2, self.options
        if self.is_url:  # a stream has its own size and rate
            got = (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            if got != (o.width, o.height):
                logger.warning("video stream %r is %dx%d, expected %dx%d", self.source,
                               int(got[0]), int(got[1]), o.width, o.height)
            return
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
            self._thread.join(2.0 + (self.options.open_timeout_s if self.is_url else 0.0))
            if self._thread.is_alive():  # stuck in a read: releasing under it would crash
                logger.warning("video reader for %r did not stop; leaving it", self.source)
                return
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
        o = self.options
        seq = 0
        failures = 0
        while not self._stop.is_set():
            ok, image = self._cap.read()
            t_receive = self._clock()
            if not ok:
                if self.is_file:
                    self._put(None)
                    return
                self.failed_reads += 1
                failures += 1
                if self.is_url and failures >= o.reconnect_after:
                    self._reconnect()
                    failures = 0
                else:
                    time.sleep(0.005)
                continue
            failures = 0
            image = self._to_output(image)
            frame = CameraFrame(t_receive - o.input_lag_s, t_receive, image, o.interlaced, seq)
            seq += 1
            self.read_count += 1
            self._put(frame)

    def _reconnect(self) -> None:
        """Reopen a URL (the stream ended or stalled); waits a little between attempts."""
        self._cap.release()
        while not self._stop.is_set():
            cap = self._open()
            if cap.isOpened():
                self._cap = cap
                self.reconnects += 1
                return
            cap.release()
            self._stop.wait(0.2)
        self._cap = self._cv2.VideoCapture()  # closed: close() releases it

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
