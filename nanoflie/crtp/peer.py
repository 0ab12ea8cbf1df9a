"""A simulated Crazyflie on UDP: cflib connects to it with ``udp://127.0.0.1:19850``.

:class:`CrtpPeer` runs one background thread: a ``select`` loop on the socket whose
timeout is the next log block or queued downlink packet, so log periods stay on an
absolute time grid. The protocol lives in :class:`~nanoflie.crtp.service.CrtpService`,
the downlink capacity model in :class:`~nanoflie.crtp.throttle.LinkShaper`.

Usage::

    with CrtpPeer(bridge, port=19850) as peer:
        ...  # cflib: SyncCrazyflie("udp://127.0.0.1:19850")
        print(peer.stats())
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from nanoflie.core.config import bounded, to_dict
from nanoflie.core.errors import LinkError
from nanoflie.crtp.bridge import FirmwareBridge
from nanoflie.crtp.packets import Address, ParseError, Port, ServiceConfig, parse_packet
from nanoflie.crtp.service import CrtpService
from nanoflie.crtp.throttle import LinkOptions, LinkShaper, LinkStats

logger = logging.getLogger(__name__)

DEFAULT_PORT = 19850
_RECV_SIZE = 2048  # larger than any CRTP packet, so oversize datagrams are seen as such


@dataclass(frozen=True)
class PeerOptions:
    protocol_version: int = bounded(12, 4, 255, "4 or more selects the V2 TOC commands")
    firmware_version: str = "nanoflie-sim"
    supervisor_bits: int = bounded(0x0B, 0, 0xFFFF, "supervisor state bitfield reply")
    link: LinkOptions = bounded(LinkOptions())
    poll_s: float = bounded(0.05, 0.001, 1.0, "longest select wait; bounds stop() latency")
    max_batch: int = bounded(256, 1, 100000, "datagrams handled before timers run again")
    error_log_interval_s: float = bounded(5.0, 0.0, 3600.0, "one log line per error kind")


@dataclass(frozen=True)
class PeerStats:
    packets_in: int
    packets_out: int
    bytes_in: int
    bytes_out: int
    errors: dict[str, int]
    ignored: dict[str, int]
    connections: int
    client: Address | None
    log_blocks: int
    log_blocks_started: int
    log_packets: int
    setpoints: int
    link: LinkStats
    log_toc_crc: int = 0
    param_toc_crc: int = 0
    extra: dict[str, float] = field(default_factory=dict)
    takeovers: int = 0  # commands from a new address after the owner went idle (session.py)
    refused: dict[str, int] = field(default_factory=dict)  # commands from non-owners, by kind
    console_packets: int = 0  # console (port 0) packets queued for the client


class _RateLimitedLog:
    """At most one warning per error kind per interval, with the count suppressed since."""

    def __init__(self, interval_s: float):
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def __call__(self, kind: str, detail: str) -> None:
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self.interval_s:
            self._suppressed[kind] += 1
            return
        self._last[kind] = now
        more = self._suppressed.pop(kind, 0)
        suffix = f" ({more} more since the last report)" if more else ""
        logger.warning("CRTP peer: %s: %s%s", kind, detail, suffix)


class CrtpPeer:
    """The CRTP peer. Binds to loopback by default; ``port=0`` picks a free port."""

    def __init__(
        self,
        bridge: FirmwareBridge,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        options: PeerOptions | None = None,
    ):
        self.options = options or PeerOptions()
        self.host = host
        self._requested_port = port
        self._log_errors = _RateLimitedLog(self.options.error_log_interval_s)
        config = ServiceConfig(
            self.options.protocol_version, self.options.firmware_version,
            self.options.supervisor_bits,
        )
        self.service = CrtpService(bridge, config, on_error=self._log_errors,
                                   on_warning=self._warn)
        self._lock = threading.Lock()
        self._shaper = LinkShaper(self.options.link, time.monotonic())
        self._sock: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._packets_in = self._bytes_in = 0
        self._packets_out = self._bytes_out = 0

    def _warn(self, kind: str, detail: str) -> None:
        """Unserved ports come once each (the service sees to it); session takeovers are
        rate-limited per kind like errors."""
        if kind == "unserved":
            logger.warning("CRTP peer: %s", detail)
        else:
            self._log_errors(kind, detail)

    # -- life cycle ------------------------------------------------------------------
    @property
    def port(self) -> int:
        if self._sock is None:
            raise LinkError("the CRTP peer is not started; call start() first")
        return self._sock.getsockname()[1]

    @property
    def uri(self) -> str:
        return f"udp://{self.host}:{self.port}"

    def start(self) -> CrtpPeer:
        if self._thread is not None:
            raise LinkError("the CRTP peer is already running; stop() it before starting again")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self._requested_port))
        except OSError as exc:
            sock.close()
            raise LinkError(
                f"cannot bind the CRTP peer to {self.host}:{self._requested_port} ({exc}); "
                "pick another port (19850-19859 are the ones cflib scans) or port=0"
            ) from exc
        sock.setblocking(False)
        self._sock = sock
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stopping.clear()
        logger.info(
            "CRTP peer on udp://%s:%d, %d log variables, %d params, options %s",
            self.host, self.port, len(self.service.log_toc), len(self.service.param_toc),
            to_dict(self.options),
        )
        self._thread = threading.Thread(target=self._run, name="CrtpPeer", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the loop and close the socket; returns within about ``poll_s``."""
        thread = self._thread
        if thread is None:
            return
        self._stopping.set()
        try:
            if self._wake_w is not None:
                self._wake_w.send(b"x")
        except OSError:
            pass
        thread.join(timeout_s)
        self._thread = None
        for s in (self._sock, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._sock = self._wake_r = self._wake_w = None
        if thread.is_alive():
            logger.error("CRTP peer thread did not stop within %.1f s", timeout_s)

    def __enter__(self) -> CrtpPeer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- public actions ----------------------------------------------------------------
    def notify_param(self, name: str) -> bool:
        """Send the client a peer-initiated update of param ``name`` (its current value).

        False when no client has connected yet. KeyError for a name not in the TOC.
        """
        with self._lock:
            reply = self.service.param_update_packet(name)
            if reply is None:
                return False
            self._shaper.submit(reply[0], reply[1], time.monotonic(), droppable=False)
        self._wake()
        return True

    def stats(self) -> PeerStats:
        with self._lock:
            svc = self.service
            blocks = svc.logs.all_blocks()
            return PeerStats(
                packets_in=self._packets_in,
                packets_out=self._packets_out,
                bytes_in=self._bytes_in,
                bytes_out=self._bytes_out,
                errors=dict(svc.errors),
                ignored=dict(svc.ignored),
                connections=svc.connections,
                client=svc.client,
                log_blocks=len(blocks),
                log_blocks_started=sum(1 for b in blocks if b.period_s is not None),
                log_packets=svc.log_packets,
                setpoints=svc.setpoints,
                link=self._shaper.stats(),
                log_toc_crc=svc.log_toc.crc,
                param_toc_crc=svc.param_toc.crc,
                takeovers=svc.session.takeovers,
                refused=dict(svc.session.refused),
                console_packets=svc.console.packets,
            )

    # -- the loop ----------------------------------------------------------------------
    def _wake(self) -> None:
        try:
            if self._wake_w is not None:
                self._wake_w.send(b"w")
        except OSError:
            pass

    def _run(self) -> None:
        sock, wake = self._sock, self._wake_r
        assert sock is not None and wake is not None
        while not self._stopping.is_set():
            try:
                timeout = self._timeout(time.monotonic())
                readable, _, _ = select.select([sock, wake], [], [], timeout)
                if wake in readable:
                    self._drain_wake(wake)
                if sock in readable:
                    self._receive_batch(sock)
                self._run_timers(sock)
            except Exception as exc:  # the loop must survive anything
                with self._lock:
                    self.service.error("loop_exception", repr(exc))
                if self._stopping.is_set():
                    break
                time.sleep(0.001)

    def _timeout(self, now: float) -> float:
        deadline = now + self.options.poll_s
        with self._lock:
            for t in (self.service.next_log_due(), self._shaper.next_ready()):
                if t is not None and t < deadline:
                    deadline = t
        return max(0.0, deadline - now)

    @staticmethod
    def _drain_wake(wake: socket.socket) -> None:
        try:
            while wake.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass

    def _receive_batch(self, sock: socket.socket) -> None:
        for _ in range(self.options.max_batch):
            try:
                data, addr = sock.recvfrom(_RECV_SIZE)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. an ICMP error surfacing on some platforms
                with self._lock:
                    self.service.error("recv_error", repr(exc))
                return
            self._handle_datagram(data, addr)

    def _handle_datagram(self, data: bytes, addr: Address) -> None:
        now = time.monotonic()
        with self._lock:
            self._packets_in += 1
            self._bytes_in += len(data)
            svc = self.service
            result = parse_packet(data)
            if result.packet is None:
                kind = "empty" if result.error == ParseError.EMPTY else "oversize"
                svc.error(kind, f"{len(data)}-byte datagram from {addr}")
                return
            try:
                if result.is_null:
                    replies = svc.handle_null(data, addr)
                else:
                    replies = svc.handle(result.packet, addr, now)
            except Exception as exc:  # a handler bug must not take the peer down: the packet
                if not svc.errors["handler_exception"]:  # is dropped; the first one's traceback
                    logger.error("CRTP peer: handling %s raised", data.hex(), exc_info=exc)
                svc.error("handler_exception", f"{data.hex()} from {addr}: {exc!r}")
                return
            for reply_addr, datagram in replies:
                kind = "control" if datagram[0] >> 4 == Port.LINKCTRL else "reply"
                self._shaper.submit(reply_addr, datagram, now, droppable=False, kind=kind)

    def _run_timers(self, sock: socket.socket) -> None:
        now = time.monotonic()
        with self._lock:
            for addr, datagram in self.service.due_log_packets(now):
                self._shaper.submit(addr, datagram, now)
            for addr, datagram in self.service.due_console_packets():
                self._shaper.submit(addr, datagram, now, droppable=False, kind="reply")
            ready = self._shaper.pop_ready(now)
        for addr, datagram in ready:
            try:
                sock.sendto(datagram, addr)
            except OSError as exc:
                with self._lock:
                    self.service.error("send_error", f"to {addr}: {exc!r}")
                continue
            with self._lock:
                self._packets_out += 1
                self._bytes_out += len(datagram)
