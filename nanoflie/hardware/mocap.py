"""Motion-capture pose sources for real flights: the simulator's UDP stream and Qualisys QTM.

Both implement the :class:`~nanoflie.core.ports.PoseSource` port: :meth:`poses` returns the
:class:`~nanoflie.core.messages.PoseEstimate` samples that arrived since the last call, stamped on
the host clock (``time.monotonic`` unless another clock is passed in).

The UDP stream (``nanoflie serve`` sends it on port + 100)
----------------------------------------------------------
A client subscribes by sending any datagram to the stream's port, and renews that at least
every ``subscription_timeout_s`` (5 s; :class:`UdpMocapSource` renews every second). Each
sample is one datagram of :data:`WIRE_SIZE` = 80 bytes, little-endian::

    4s  magic  b"NFMC"
    I   seq    sample counter (uint32, wraps)
    d   t      measurement time, simulator seconds
    d   t_unix measurement time on the sender's wall clock (time.time())
    ddd p      position of the body in the world frame, m
    dddd q     rotation world-to-body, w x y z

Samples leave the server after the scenario's mocap lag, with its noise and dropouts
(:class:`~nanoflie.sim.mocap.MocapOptions`). The receiver dates a sample by ``t_unix``: its
host-clock measurement time is ``t_receive - (time.time() - t_unix)``; that is exact on the
same machine and as good as NTP between two machines. ``stamp="lag"`` dates it
``t_receive - assumed_lag_s`` instead.
"""

from __future__ import annotations

import logging
import queue
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import LinkError
from nanoflie.core.geometry.rotation import R_to_quat
from nanoflie.core.messages import PoseEstimate
from nanoflie.hardware._optional import require
from nanoflie.wire.side_streams import PORT_OFFSETS

logger = logging.getLogger(__name__)

WIRE_MAGIC = b"NFMC"
WIRE_FORMAT = "<4sIdd3d4d"
WIRE_SIZE = struct.calcsize(WIRE_FORMAT)
MOCAP_PORT_OFFSET = PORT_OFFSETS["mocap"]


@dataclass(frozen=True, slots=True)
class MocapSample:
    """One datagram of the UDP stream, decoded."""

    seq: int
    t: float
    t_unix: float
    p_BinW: np.ndarray
    q_WtoB_wxyz: np.ndarray


def encode_sample(seq: int, t: float, t_unix: float, p_BinW, q_WtoB_wxyz) -> bytes:
    p = [float(x) for x in p_BinW]
    q = [float(x) for x in q_WtoB_wxyz]
    return struct.pack(WIRE_FORMAT, WIRE_MAGIC, seq & 0xFFFFFFFF, t, t_unix, *p, *q)


def decode_sample(data: bytes) -> MocapSample:
    """Decode one datagram; ValueError names what is wrong with it."""
    if len(data) != WIRE_SIZE:
        raise ValueError(f"mocap datagram of {len(data)} bytes, expected {WIRE_SIZE}")
    magic, seq, t, t_unix, *rest = struct.unpack(WIRE_FORMAT, data)
    if magic != WIRE_MAGIC:
        raise ValueError(f"mocap datagram with magic {magic!r}, expected {WIRE_MAGIC!r}")
    return MocapSample(seq, t, t_unix, np.array(rest[:3]), np.array(rest[3:]))


@dataclass(frozen=True)
class UdpMocapOptions:
    stamp: Literal["sender", "lag"] = "sender"
    assumed_lag_s: float = bounded(0.003, 0.0, 2.0, "used when stamp='lag'")
    resubscribe_s: float = bounded(1.0, 0.05, 60.0, "how often the subscription is renewed")
    queue_size: int = bounded(10000, 1, 10_000_000, "oldest samples are dropped beyond it")
    stale_s: float = bounded(1.0, 0.01, 60.0, "no sample for this long: is_stale() is true")


class UdpMocapSource:
    """Receives the ``nanoflie serve`` mocap stream in a background thread.

    Use as a context manager, or call :meth:`start` and :meth:`close`.
    """

    name = "mocap"

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 19950,
        options: UdpMocapOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.options = options or UdpMocapOptions()
        self.address = (host, port)
        self._clock = clock
        self._queue: queue.Queue[PoseEstimate] = queue.Queue(self.options.queue_size)
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.received = 0
        self.malformed = 0
        self.lost = 0  # gaps in the sequence numbers
        self.last_receive: float | None = None
        self._last_seq: int | None = None

    def start(self) -> UdpMocapSource:
        if self._thread is not None:
            raise LinkError("the mocap source is already started")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(self.address)
        sock.settimeout(0.05)
        self._sock = sock
        self._stop.clear()
        self._subscribe()
        self._thread = threading.Thread(target=self._run, name="UdpMocapSource", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpMocapSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poses(self) -> list[PoseEstimate]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def is_stale(self) -> bool:
        last = self.last_receive
        return last is None or self._clock() - last > self.options.stale_s

    def _subscribe(self) -> None:
        try:
            if self._sock is not None:
                self._sock.send(b"subscribe")
        except OSError as exc:  # nobody listening yet: keep trying
            logger.debug("mocap subscribe to %s failed: %r", self.address, exc)

    def _run(self) -> None:
        sock = self._sock
        assert sock is not None
        next_sub = self._clock() + self.options.resubscribe_s
        while not self._stop.is_set():
            now = self._clock()
            if now >= next_sub:
                self._subscribe()
                next_sub = now + self.options.resubscribe_s
            try:
                data = sock.recv(256)
            except TimeoutError:
                continue
            except OSError:  # ICMP refused: the server is not up (yet); retry shortly
                time.sleep(0.05)
                continue
            t_receive = self._clock()
            self._handle(data, t_receive, time.time())

    def _handle(self, data: bytes, t_receive: float, unix_now: float) -> None:
        try:
            s = decode_sample(data)
        except ValueError as exc:
            self.malformed += 1
            logger.debug("mocap: %s", exc)
            return
        if self._last_seq is not None:
            gap = (s.seq - self._last_seq - 1) & 0xFFFFFFFF
            if gap < 1 << 31:
                self.lost += gap
        self._last_seq = s.seq
        if self.options.stamp == "sender":
            t = t_receive - max(0.0, unix_now - s.t_unix)
        else:
            t = t_receive - self.options.assumed_lag_s
        valid = bool(np.all(np.isfinite(s.p_BinW)) and np.all(np.isfinite(s.q_WtoB_wxyz)))
        pose = PoseEstimate(t, s.p_BinW, s.q_WtoB_wxyz, self.name, valid, t_receive)
        self.received += 1
        self.last_receive = t_receive
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(pose)


# -- Qualisys ------------------------------------------------------------------------------


@dataclass(frozen=True)
class QualisysOptions:
    body_index: int = bounded(0, 0, 255, "index of the rigid body in QTM's 6DOF list")
    assumed_lag_s: float = bounded(0.003, 0.0, 1.0, "QTM processing and network lag")
    connect_timeout_s: float = bounded(5.0, 0.1, 60.0)
    queue_size: int = bounded(10000, 1, 10_000_000)


def qtm_body_to_pose(position_mm, matrix_col_major, t: float, t_receive: float) -> PoseEstimate:
    """A QTM 6DOF body (position in mm, 3x3 rotation column-major) as a PoseEstimate.

    QTM sends NaN for a body it does not see: the pose is then marked invalid.
    """
    p = np.asarray([float(v) for v in position_mm]) / 1000.0
    R = np.asarray([float(v) for v in matrix_col_major]).reshape(3, 3).T
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        return PoseEstimate(t, p, np.array([1.0, 0.0, 0.0, 0.0]), "qualisys", False, t_receive)
    return PoseEstimate(t, p, R_to_quat(R), "qualisys", True, t_receive)


class QualisysSource:
    """6DOF poses from Qualisys Track Manager through ``qtm-rt`` (optional dependency).

    ``qtm-rt`` is asyncio-based: the connection and the stream live on an event loop in a
    background thread, and each packet is converted and queued.
    """

    name = "qualisys"

    def __init__(
        self,
        host: str,
        options: QualisysOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self._qtm = require("qtm_rt", "qtm-rt", "Qualisys motion capture")
        self.host = host
        self.options = options or QualisysOptions()
        self._clock = clock
        self._queue: queue.Queue[PoseEstimate] = queue.Queue(self.options.queue_size)
        self._thread: threading.Thread | None = None
        self._loop = None
        self._connected = threading.Event()
        self._error: BaseException | None = None

    def start(self) -> QualisysSource:
        import asyncio

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._setup())
                loop.run_forever()
            except BaseException as exc:  # reported to the caller of start()
                self._error = exc
                self._connected.set()
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="QualisysSource", daemon=True)
        self._thread.start()
        if not self._connected.wait(self.options.connect_timeout_s):
            raise LinkError(
                f"no answer from QTM at {self.host} within {self.options.connect_timeout_s} s; "
                "is QTM running with real-time output enabled?"
            )
        if self._error is not None:
            raise LinkError(f"cannot stream from QTM at {self.host}: {self._error}")
        return self

    async def _setup(self) -> None:
        connection = await self._qtm.connect(self.host)
        if connection is None:
            raise LinkError(f"qtm_rt.connect({self.host!r}) failed")
        self._connection = connection
        await connection.stream_frames(components=["6d"], on_packet=self._on_packet)
        self._connected.set()

    def _on_packet(self, packet) -> None:
        t_receive = self._clock()
        _, bodies = packet.get_6d()
        i = self.options.body_index
        if i >= len(bodies):
            return
        position, rotation = bodies[i]
        pose = qtm_body_to_pose(
            (position.x, position.y, position.z), rotation.matrix,
            t_receive - self.options.assumed_lag_s, t_receive,
        )
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(pose)

    def poses(self) -> list[PoseEstimate]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        loop = self._loop
        if loop is not None and loop.is_running():
            loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def __enter__(self) -> QualisysSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
