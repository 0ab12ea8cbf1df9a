"""Contract: a reply flood cannot stall the CRTP peer or grow its queue (issue "Hardening" 1).

Short, bounded floods on loopback against a real :class:`CrtpPeer` with the default link
model (``delay`` mode, 5,900 B/s): each flood sends a fixed number of datagrams, gives up
after a few seconds, and stops by itself. After it the peer must answer an echo within 1 s,
its queue must have stayed within the configured slots, and the replies it had no room for
must be counted as dropped. The 60 s soak with RSS sampling is benchmarks/bench_crtp_flood.py.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest
from hil_common import within  # noqa: E402

from nanoflie.crtp.bridge import FakeFirmware
from nanoflie.crtp.peer import CrtpPeer
from nanoflie.crtp.throttle import LinkOptions, LinkShaper

pytestmark = pytest.mark.system

TOC_INFO = b"\x5c\x03"  # log TOC info V2: a 9-byte reply each
ECHO_FLOOD = b"\xfc" + bytes(range(29))  # a full-size echo: a 30-byte reply each
SETPOINT = b"\x3c" + struct.pack("<fffH", 0.0, 0.0, 0.0, 0)
FLOOD_PACKETS = 20_000
FLOOD_TIME_S = 3.0
ADDR = ("127.0.0.1", 1)


@pytest.fixture
def firmware() -> FakeFirmware:
    return FakeFirmware.with_standard_names()


@pytest.fixture
def peer(firmware):
    with CrtpPeer(firmware, port=0) as p:
        assert p.options.link.mode == "delay"  # the real link model, not "off"
        yield p


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def flood(socks: list[socket.socket], port: int, packets: list[bytes], n: int) -> int:
    """Send ``n`` datagrams round-robin over ``socks`` and ``packets``; bounded in time."""
    deadline = time.monotonic() + FLOOD_TIME_S
    sent = 0
    while sent < n and time.monotonic() < deadline:
        sock = socks[sent % len(socks)]
        try:
            sock.sendto(packets[sent % len(packets)], ("127.0.0.1", port))
        except OSError:  # a full send buffer: loopback is faster than the peer
            time.sleep(0.0005)
            continue
        sent += 1
    return sent


def echo_round_trip(sock: socket.socket, port: int, timeout_s: float) -> float | None:
    """Seconds from the first echo until one comes back; other replies are drained.

    The echo is repeated every 0.2 s, as a client's link check is: one sent while the
    peer still works through the flood's backlog may be dropped, as on the radio.
    """
    tag = b"\xfcflood-over"
    sock.settimeout(0.02)
    t0 = next_ping = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if time.monotonic() >= next_ping:
            sock.sendto(tag, ("127.0.0.1", port))
            next_ping += 0.2
        try:
            data = sock.recv(64)
        except TimeoutError:
            continue
        if data == tag:
            return time.monotonic() - t0
    return None


class QueueWatch:
    """Samples the peer's queue length while a flood runs."""

    def __init__(self, peer: CrtpPeer):
        self.peer, self.max_queued, self.max_clients = peer, 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            link = self.peer.stats().link
            self.max_queued = max(self.max_queued, link.queued)
            self.max_clients = max(self.max_clients, link.clients_queued)

    def __enter__(self) -> QueueWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(1.0)


@pytest.mark.parametrize("packet", [TOC_INFO, ECHO_FLOOD], ids=["toc_info", "echo"])
def test_flood_is_bounded_and_the_peer_answers_within_1s(peer, firmware, packet, record_property):
    opts = peer.options.link
    with _socket() as sock, QueueWatch(peer) as watch:
        sent = flood([sock], peer.port, [packet] * 99 + [SETPOINT], FLOOD_PACKETS)
        rtt = echo_round_trip(sock, peer.port, 1.0)
    link = peer.stats().link
    record_property("sent", sent)
    record_property("echo_after_flood_s", rtt)
    record_property("replies_dropped", link.replies_dropped)
    record_property("max_queued", link.max_queued)
    assert sent > 5000
    assert rtt is not None and rtt < 1.0
    assert link.max_queued <= opts.queue_depth + opts.control_depth
    assert watch.max_queued <= opts.queue_depth + opts.control_depth
    assert link.replies_dropped > 0 and link.packets_dropped >= link.replies_dropped
    assert len(firmware.setpoints) > 0  # the commander was heard through the flood
    assert peer.stats().setpoints == len(firmware.setpoints)


def test_many_source_addresses_share_a_bounded_queue(peer):
    opts = peer.options.link
    socks = [_socket() for _ in range(opts.max_clients + 8)]
    try:
        with QueueWatch(peer) as watch:
            flood(socks, peer.port, [ECHO_FLOOD, TOC_INFO], FLOOD_PACKETS)
            rtt = echo_round_trip(socks[0], peer.port, 1.0)
    finally:
        for s in socks:
            s.close()
    link = peer.stats().link
    assert rtt is not None and rtt < 1.0
    assert watch.max_clients <= opts.max_clients
    assert link.max_queued <= opts.max_clients * (opts.queue_depth + opts.control_depth)
    assert link.replies_dropped > 0


def test_cflib_connects_after_a_flood(peer, tmp_path):
    cflib_crtp = pytest.importorskip("cflib.crtp")
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib_crtp.init_drivers()
    with _socket() as sock:
        flood([sock], peer.port, [TOC_INFO], FLOOD_PACKETS)
    scf = SyncCrazyflie(peer.uri, cf=Crazyflie(rw_cache=str(tmp_path)))
    t0 = time.monotonic()
    within(2.0, scf.open_link)
    within(2.0, scf.wait_for_params)
    elapsed = time.monotonic() - t0
    within(5.0, scf.close_link)
    assert peer.stats().connections == 1
    assert elapsed < 2.0


# -- the bucket alone ------------------------------------------------------------------


def test_bucket_never_goes_below_zero_and_replies_drop_without_a_slot():
    opts = LinkOptions(capacity_B_s=1000.0, burst_B=100.0, queue_depth=4, control_depth=2)
    shaper = LinkShaper(opts, now=0.0)
    accepted = [shaper.submit(ADDR, bytes(30), 0.0, droppable=False) for _ in range(10)]
    assert accepted == [True] * 4 + [False] * 6
    assert shaper.tokens >= 0.0
    # the echo has its own slots: a full reply queue does not crowd it out
    assert shaper.submit(ADDR, b"\xfc1", 0.0, kind="control")
    assert shaper.submit(ADDR, b"\xfc2", 0.0, kind="control")
    # ... and a full control queue keeps the newest echo, in the oldest one's place
    assert shaper.submit(ADDR, b"\xfc3", 0.0, kind="control")
    stats = shaper.stats()
    assert stats.replies_dropped == 7 and stats.queued == 6 and stats.max_queued == 6
    t, sent = 0.0, []
    while shaper.next_ready() is not None:
        t = shaper.next_ready()
        sent += [data for _, data in shaper.pop_ready(t)]
        assert shaper.tokens >= 0.0
    assert sent[4:] == [b"\xfc3", b"\xfc2"]
    assert t == pytest.approx((4 * 30 + 2 * 2 - 100) / 1000.0)
    assert shaper.submit(ADDR, bytes(30), t, droppable=False)  # slots free again


def test_queued_clients_are_bounded():
    shaper = LinkShaper(LinkOptions(max_clients=2, queue_depth=1), now=0.0)
    ok = [shaper.submit(("127.0.0.1", p), bytes(31), 0.0, droppable=False) for p in range(5)]
    assert ok == [True, True, False, False, False]
    assert shaper.stats().clients_queued == 2
    shaper.pop_ready(10.0)
    assert shaper.stats().clients_queued == 0 and shaper.stats().queued == 0
