"""Sensor streams from hardware or ``nanoflie serve``, as ``nanoflie.core.ports.SensorStream``.

Each reader receives in a background thread (video and mocap: their adapter's), stamps what
arrives on the host clock (``clock``, ``time.monotonic`` by default) and returns it from
:meth:`poll` in *flight* time:
host time minus the flight origin ``t0``. ``t0`` may be set after construction (the flight
origin is the arrival of the first pose); until it is set :meth:`poll` returns nothing and
keeps what arrived (up to ``queue_size``, oldest dropped; a call still takes in what arrived,
so ``first_receive``, the host time of the first message, is up to date). Readers made with
``drop_before_origin`` (video and depth by default) then discard what was received before the
origin: a video stream's first frames are FFmpeg's probe backlog, stamped when they are read.

Bad input (a truncated or garbage packet, a corrupt frame) is counted in ``counts`` and skipped,
never raised; a stalled stream just returns nothing; a lost connection is retried.

================  ===================================  ====================================
class             source                               messages
================  ===================================  ====================================
VideoFrameStream  URL or device, ``VideoCaptureSource``  ``CameraFrame``
DepthNetStream    TCP, :mod:`nanoflie.wire.side_streams`   ``DepthFrame``
GroundBaroStream  UDP, :mod:`nanoflie.wire.side_streams`   ``Baro``
MocapPoseStream   UDP, ``UdpMocapSource``                 ``PoseEstimate``
================  ===================================  ====================================
"""

from __future__ import annotations

import logging
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

from nanoflie.core.config import bounded
from nanoflie.core.messages import Baro, CameraFrame, DepthFrame, PoseEstimate
from nanoflie.hardware.camera import VideoCaptureOptions, VideoCaptureSource
from nanoflie.hardware.mocap import UdpMocapOptions, UdpMocapSource
from nanoflie.sim.sensors.baro import altitude_asl_m
from nanoflie.wire.side_streams import DepthFrameParser, decode_ground_baro

logger = logging.getLogger(__name__)

Address = tuple[str, int]


@dataclass(frozen=True)
class NetStreamOptions:
    """A depth or barometer stream over the network."""

    stamp: Literal["sender", "lag"] = "sender"  # date by the sender's t_unix, or by input_lag_s
    input_lag_s: float = bounded(0.02, 0.0, 2.0, "capture to receive, with stamp='lag'")
    queue_size: int = bounded(64, 1, 100_000, "messages kept between polls, oldest dropped")
    reconnect_s: float = bounded(0.2, 0.01, 10.0, "wait before reconnecting (TCP)")
    resubscribe_s: float = bounded(1.0, 0.05, 60.0, "subscription renewal (UDP)")
    timeout_s: float = bounded(0.05, 0.005, 5.0, "socket timeout of the reader thread")


class _PolledStream:
    """Host-stamped messages in a bounded queue, handed out in flight time."""

    name = "stream"

    def __init__(
        self,
        clock: Callable[[], float],
        t0: float | None,
        queue_size: int,
        drop_before_origin: bool,
    ) -> None:
        self._clock = clock
        self.t0 = t0
        self.drop_before_origin = drop_before_origin
        self._queue: queue.Queue[tuple[float, Any]] = queue.Queue(queue_size)
        self.first_receive: float | None = None  # host time of the first message
        self.last_receive: float | None = None
        self.counts: dict[str, int] = {
            "received": 0,
            "queue_dropped": 0,
            "before_origin": 0,
            "malformed": 0,
        }

    def next_event_t(self) -> float:
        return math.inf

    def flight_time(self) -> float:
        """Flight time now on this stream's clock (host time minus ``t0``)."""
        return self._clock() - (self.t0 or 0.0)

    def _push(self, t_receive_host: float, item: Any) -> None:
        if self.first_receive is None:
            self.first_receive = t_receive_host
        self.last_receive = t_receive_host
        self.counts["received"] += 1
        while True:
            try:
                self._queue.put_nowait((t_receive_host, item))
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.counts["queue_dropped"] += 1
                except queue.Empty:
                    pass

    def poll(self, t: float) -> list[object]:
        """What arrived since the last call, in flight time (nothing while ``t0`` is unset)."""
        t0 = self.t0
        if t0 is None:
            return []
        out: list[object] = []
        while True:
            try:
                t_rx, item = self._queue.get_nowait()
            except queue.Empty:
                return out
            if self.drop_before_origin and t_rx < t0:
                self.counts["before_origin"] += 1
                continue
            out.append(self._to_flight(item, t0))

    def _to_flight(self, item: Any, t0: float) -> object:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError


# -- video --------------------------------------------------------------------------------------


class FrameCounter:
    """The camera's frame number from the receive times, counting the frames lost upstream.

    The camera runs at ``period_s`` whether or not every frame reaches the host (a capture
    card's or the network's drops, ``nanoflie serve``'s renderer behind); a reader only counts
    what it gets. Frame n is expected at ``phase + n * period_s``, ``phase`` the earliest
    arrival seen (the least delayed): an arrival up to ``late_frac`` of a period after its
    slot, or ``1 - late_frac`` before, keeps the slot's number; a later one counts the frames
    missed. ``phase`` follows a slower clock by ``relax`` of each late arrival's delay.

    The phase starts at the first arrival. If that one was itself late, by more than
    ``1 - late_frac`` of a period, an on-time frame after lost ones looks that much early and
    takes the number before its own: the spread of arrival delays must stay within one
    period for any counter to tell the two apart, and it does once an on-time frame has set
    the phase (every frame after is numbered right for delays up to ``late_frac``).
    """

    def __init__(self, period_s: float, late_frac: float = 0.75, relax: float = 0.01) -> None:
        self.period_s, self.late_frac, self.relax = period_s, late_frac, relax
        self._phase: float | None = None
        self._last = -1
        self.missed = 0

    def number(self, t_receive: float) -> int:
        """The number of the frame received at ``t_receive`` (host seconds), from 0."""
        if self._phase is None:
            self._phase, self._last = t_receive, 0
            return 0
        x = (t_receive - self._phase) / self.period_s
        n = max(self._last + 1, math.floor(x + 1.0 - self.late_frac))
        delay = t_receive - (self._phase + n * self.period_s)
        self._phase += delay if delay < 0.0 else self.relax * delay
        self.missed += n - self._last - 1
        self._last = n
        return n


class VideoFrameStream(_PolledStream):
    """Camera frames from a V4L2 device or a stream URL (``nanoflie serve``'s ``video_url``).

    ``t_capture`` is ``t_receive - options.input_lag_s`` (the digitiser's measured lag), as
    :class:`~nanoflie.hardware.camera.VideoCaptureSource` stamps it. ``seq`` is the camera's
    frame number (:class:`FrameCounter`: frames lost before the host are counted, in
    ``counts["missed"]``), which the SLAM's timestamp filter needs. Raises
    :class:`~nanoflie.core.errors.FrameError` when the source cannot be opened at all.
    """

    name = "camera"

    def __init__(
        self,
        url: str | int,
        clock: Callable[[], float] = time.monotonic,
        t0: float | None = None,
        options: VideoCaptureOptions | None = None,
        *,
        drop_before_origin: bool = True,
    ) -> None:
        o = options or VideoCaptureOptions()
        super().__init__(clock, t0, o.queue_size, drop_before_origin)
        self.counter = FrameCounter(1.0 / o.fps)
        self.source = VideoCaptureSource(url, o, clock).start()

    def poll(self, t: float) -> list[object]:
        for f in self.source.frames():
            self._push(f.t_receive, replace(f, seq=self.counter.number(f.t_receive)))
        self.counts["malformed"] = self.source.failed_reads
        self.counts["capture_dropped"] = self.source.dropped
        self.counts["missed"] = self.counter.missed
        return super().poll(t)

    def _to_flight(self, item: CameraFrame, t0: float) -> CameraFrame:
        return CameraFrame(
            item.t_capture - t0, item.t_receive - t0, item.image, item.interlaced, item.seq
        )

    def close(self) -> None:
        self.source.close()


# -- depth --------------------------------------------------------------------------------------


class DepthNetStream(_PolledStream):
    """Depth frames over TCP in the ``NFDP`` framing (:mod:`nanoflie.wire.side_streams`)."""

    name = "kinect"

    def __init__(
        self,
        address: Address,
        clock: Callable[[], float] = time.monotonic,
        t0: float | None = None,
        options: NetStreamOptions | None = None,
        *,
        drop_before_origin: bool = True,
    ) -> None:
        self.options = o = options or NetStreamOptions()
        super().__init__(clock, t0, o.queue_size, drop_before_origin)
        self.address = (address[0], int(address[1]))
        self.parser = DepthFrameParser()
        self.connects = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="DepthNetStream", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        o = self.options
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(self.address, timeout=max(o.timeout_s, 0.5))
            except OSError:
                self._stop.wait(o.reconnect_s)
                continue
            self.connects += 1
            try:
                sock.settimeout(o.timeout_s)
                self._receive(sock)
            finally:
                sock.close()
                if self.parser.pending_bytes:
                    self.counts["truncated"] = self.counts.get("truncated", 0) + 1
                self.parser.reset()
            self._stop.wait(o.reconnect_s)

    def _receive(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                data = sock.recv(1 << 20)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            packets = self.parser.feed(data)
            self.counts["malformed"] = (
                self.parser.counts["resyncs"] + self.parser.counts["crc_errors"]
            )
            if not packets:
                continue
            t_rx, unix_now = self._clock(), time.time()
            for p in packets:
                self._push(t_rx, (t_rx, self._capture_host(t_rx, unix_now, p.t_unix), p))

    def _capture_host(self, t_rx: float, unix_now: float, t_unix: float) -> float:
        if self.options.stamp == "sender":
            return t_rx - max(0.0, unix_now - t_unix)
        return t_rx - self.options.input_lag_s

    def _to_flight(self, item: Any, t0: float) -> DepthFrame:
        t_rx, t_cap, p = item
        return DepthFrame(t_cap - t0, t_rx - t0, p.depth_m, p.seq)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


# -- UDP subscriptions: ground barometer and mocap ---------------------------------------------


class GroundBaroStream(_PolledStream):
    """The ground reference barometer over UDP (``NFGB``; subscribe by sending a datagram)."""

    name = "ground_baro"

    def __init__(
        self,
        address: Address,
        clock: Callable[[], float] = time.monotonic,
        t0: float | None = None,
        options: NetStreamOptions | None = None,
        *,
        drop_before_origin: bool = False,
    ) -> None:
        self.options = o = options or NetStreamOptions()
        super().__init__(clock, t0, o.queue_size, drop_before_origin)
        self.address = (address[0], int(address[1]))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(self.address)
        self._sock.settimeout(o.timeout_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="GroundBaroStream", daemon=True)
        self._thread.start()

    def _subscribe(self) -> None:
        try:
            self._sock.send(b"subscribe")
        except OSError as exc:  # nobody listening yet: keep trying
            logger.debug("ground baro subscribe to %s failed: %r", self.address, exc)

    def _run(self) -> None:
        o = self.options
        next_sub = -math.inf
        while not self._stop.is_set():
            now = self._clock()
            if now >= next_sub:
                self._subscribe()
                next_sub = now + o.resubscribe_s
            try:
                data = self._sock.recv(512)
            except TimeoutError:
                continue
            except OSError:  # ICMP refused: not up (yet)
                self._stop.wait(0.05)
                continue
            self._handle(data, self._clock(), time.time())

    def _handle(self, data: bytes, t_rx: float, unix_now: float) -> None:
        try:
            s = decode_ground_baro(data)
        except ValueError as exc:
            self.counts["malformed"] += 1
            logger.debug("ground baro: %s", exc)
            return
        if self.options.stamp == "sender":
            t = t_rx - max(0.0, unix_now - s.t_unix)
        else:
            t = t_rx - self.options.input_lag_s
        self._push(t_rx, (t, s.pressure_pa, s.temperature_c))

    def _to_flight(self, item: Any, t0: float) -> Baro:
        t, p, temp = item
        return Baro(t - t0, p, temp, float(altitude_asl_m(p)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self._sock.close()


class MocapPoseStream(_PolledStream):
    """Motion-capture poses from ``nanoflie serve``'s UDP stream (``UdpMocapSource``)."""

    name = "mocap"

    def __init__(
        self,
        address: Address,
        clock: Callable[[], float] = time.monotonic,
        t0: float | None = None,
        options: UdpMocapOptions | None = None,
        *,
        drop_before_origin: bool = False,
    ) -> None:
        o = options or UdpMocapOptions()
        super().__init__(clock, t0, o.queue_size, drop_before_origin)
        self.source = UdpMocapSource(address[0], int(address[1]), o, clock).start()

    def poll(self, t: float) -> list[object]:
        for p in self.source.poses():
            self._push(p.t_receive if p.t_receive is not None else self._clock(), p)
        self.counts["malformed"] = self.source.malformed
        self.counts["lost"] = self.source.lost
        return super().poll(t)

    def _to_flight(self, item: PoseEstimate, t0: float) -> PoseEstimate:
        t_rx = None if item.t_receive is None else item.t_receive - t0
        return PoseEstimate(
            item.t - t0, item.p_BinW, item.q_WtoB_wxyz, item.source, item.valid, t_rx
        )

    def close(self) -> None:
        self.source.close()
