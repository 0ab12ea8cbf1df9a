"""A Kinect v1 depth camera through libfreenect's Python binding (optional: ``freenect``).

:class:`KinectSource` implements the :class:`~nanoflie.core.ports.DepthSource` port. A reader
thread polls ``freenect.sync_get_depth`` in millimetres and converts each frame to
:class:`~nanoflie.core.messages.DepthFrame` in float32 metres with NaN where the Kinect has no
depth (REP 118: 0 mm is invalid), stamped ``t_receive`` on the host clock and ``t_capture =
t_receive - input_lag_s``.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import FrameError
from nanoflie.core.messages import DepthFrame
from nanoflie.hardware._optional import require


@dataclass(frozen=True)
class KinectOptions:
    device_index: int = bounded(0, 0, 16)
    input_lag_s: float = bounded(0.02, 0.0, 1.0, "capture to receive (thesis: about 20 ms)")
    min_range_m: float = bounded(0.5, 0.0, 10.0, "nearer readings are marked invalid")
    max_range_m: float = bounded(4.5, 0.1, 20.0, "farther readings are marked invalid")
    queue_size: int = bounded(4, 1, 1000)


def depth_mm_to_m(depth_mm: np.ndarray, min_m: float, max_m: float) -> np.ndarray:
    """uint16 millimetres to float32 metres, NaN outside [min_m, max_m] and at 0 (REP 118)."""
    d = np.asarray(depth_mm).astype(np.float32) / 1000.0
    d[(d <= 0.0) | (d < min_m) | (d > max_m)] = np.nan
    return d


class KinectSource:
    """Depth frames from a Kinect v1 (needs ``freenect`` and a connected sensor)."""

    def __init__(self, options: KinectOptions | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self._fn = require("freenect", "freenect", "the Kinect depth camera")
        self.options = options or KinectOptions()
        self._clock = clock
        self._queue: queue.Queue[DepthFrame] = queue.Queue(self.options.queue_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    def start(self) -> KinectSource:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="Kinect", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        try:
            self._fn.sync_stop()
        except Exception:  # the binding may not be initialised
            pass

    def __enter__(self) -> KinectSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def depth_frames(self) -> list[DepthFrame]:
        self.start()
        if self.error is not None:
            raise FrameError(self.error)
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def _run(self) -> None:
        o, fn = self.options, self._fn
        seq = 0
        while not self._stop.is_set():
            result = fn.sync_get_depth(o.device_index, fn.DEPTH_MM)
            t_receive = self._clock()
            if result is None:
                self.error = (f"no Kinect at index {o.device_index}: check USB power and "
                              "that no other process holds the device")
                return
            depth, _ = result
            frame = DepthFrame(t_receive - o.input_lag_s, t_receive,
                               depth_mm_to_m(depth, o.min_range_m, o.max_range_m), seq)
            seq += 1
            if self._queue.full():
                self._queue.get_nowait()
            self._queue.put_nowait(frame)
