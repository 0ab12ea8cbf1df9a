"""The VI-SLAM off the flight loop's thread, for flights on the wall clock (hardware).

On the sim clock the SLAM runs inside the loop and its poses are handed on a modelled
``processing_latency_s`` later, so that runs repeat bit for bit. On the wall clock a frame
takes what it takes (tens of milliseconds, the first map's bundle adjustment hundreds), and
the loop must keep sending setpoints at 100 Hz meanwhile. :class:`SlamWorker` owns the
:class:`~nanoflie.estimation.vislam.manager.VisualInertialSlam` in a thread of its own: the
loop hands it the telemetry and the frames in the order they arrived, and collects each
frame's result stamped with the flight time it was ready (:class:`SlamResult`).

Frames wait at most ``max_pending`` deep: when the SLAM falls behind, the oldest waiting frame
is skipped (``dropped``), never the telemetry, so the newest frame is the next one processed.
Before it takes a frame the worker feeds the SLAM all the telemetry waiting, also what arrived
after the frame: the attitude at the frame's time is then interpolated, not extrapolated.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nanoflie.core.messages import Baro, CameraFrame, PoseEstimate


@dataclass(frozen=True)
class SlamResult:
    """One frame through the SLAM, as the worker saw it right after."""

    frame: CameraFrame
    raw: list[PoseEstimate]
    t_ready: float  # flight time the result was ready
    wall_ms: float
    state: str  # the SLAM's state after the frame
    v_W: np.ndarray  # its velocity estimate
    R_StoW: np.ndarray
    relocalisations: int
    corrupt_detected: bool
    stats: Any  # the frame's FrameStats
    features: Any  # the frame's features (for observers)


class SlamWorker:
    """Runs ``slam`` on a thread: telemetry and frames in, :class:`SlamResult` out."""

    def __init__(
        self, slam: Any, now: Callable[[], float], wall: Callable[[], float],
        max_pending: int = 1,
    ) -> None:  # fmt: skip
        self.slam, self.now, self.wall = slam, now, wall
        self.max_pending = max_pending
        self._items: deque[tuple[str, Any]] = deque()
        self._frames_waiting = 0
        self._results: deque[SlamResult] = deque()
        self._cond = threading.Condition()
        self._stop = False
        self.error: BaseException | None = None
        self.dropped = 0
        self.state = slam.state  # the state after the newest result collected
        self._thread = threading.Thread(target=self._run, name="vislam-slam", daemon=True)
        self._thread.start()

    # --- the loop's side --------------------------------------------------------------------
    def feed(self, messages: list[object]) -> None:
        """Onboard telemetry, for the SLAM's attitude and barometer buffers."""
        self._put("feed", messages)

    def feed_reference_baro(self, msg: Baro) -> None:
        self._put("ref", msg)

    def submit(self, frame: CameraFrame) -> None:
        with self._cond:
            if self._frames_waiting >= self.max_pending:
                k = next(i for i, (kind, _) in enumerate(self._items) if kind == "frame")
                del self._items[k]
                self._frames_waiting -= 1
                self.dropped += 1
            self._items.append(("frame", frame))
            self._frames_waiting += 1
            self._cond.notify()

    def results(self) -> list[SlamResult]:
        """The frames finished since the last call, oldest first (re-raises a SLAM error)."""
        if self.error is not None:
            err, self.error = self.error, None
            raise err
        out: list[SlamResult] = []
        while self._results:
            out.append(self._results.popleft())
        if out:
            self.state = out[-1].state
        return out

    def close(self) -> None:
        """Stop after the item in hand; what still waits is left unprocessed."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join()

    def _put(self, kind: str, item: Any) -> None:
        with self._cond:
            self._items.append((kind, item))
            self._cond.notify()

    # --- the worker's side ------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                kind, item = self._items.popleft()
                todo = [(kind, item)]
                if kind == "frame":
                    self._frames_waiting -= 1
                    todo = [x for x in self._items if x[0] != "frame"] + todo
                    frames = [x for x in self._items if x[0] == "frame"]
                    self._items.clear()
                    self._items.extend(frames)
            try:
                for kind, item in todo:
                    self._process(kind, item)
            except BaseException as exc:  # handed to the loop by results()
                self.error = exc
                return

    def _process(self, kind: str, item: Any) -> None:
        slam = self.slam
        if kind == "feed":
            slam.feed(item)
            return
        if kind == "ref":
            slam.feed_baro(item, reference=True)
            return
        w0 = self.wall()
        before = slam.counts["corrupt"]
        raw = slam.feed_frame(item)
        ms = (self.wall() - w0) * 1e3
        self._results.append(
            SlamResult(
                frame=item,
                raw=raw,
                t_ready=self.now(),
                wall_ms=ms,
                state=slam.state,
                v_W=slam.velocity_W.copy(),
                R_StoW=slam.R_StoW.copy(),
                relocalisations=slam.counts["relocalisations"],
                corrupt_detected=slam.counts["corrupt"] > before,
                stats=slam.stats[-1],
                features=slam.last_features,
            )
        )
