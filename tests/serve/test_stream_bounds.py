"""Contract: ``nanoflie serve``'s side streams are bounded (issue 28, item 5).

Subscribers per UDP stream, connections (and so threads) per video or depth server, and the
time ``close()`` takes with clients that never read. Outcomes are asserted (how many were let
in, how many threads exist, that close returned), with time bounds far above the fixed
behaviour and far below the old one (about 1 s per stalled client).
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from hil_common import served

from nanoflie.scenario import load_scenario
from nanoflie.serve.publishers import TcpFramePublisher, UdpPublisher, VideoHttpServer

pytestmark = pytest.mark.system


def _sockets(n: int, kind=socket.SOCK_DGRAM) -> list[socket.socket]:
    return [socket.socket(socket.AF_INET, kind) for _ in range(n)]


def test_mocap_and_truth_subscribers_are_capped():
    with served(load_scenario("hover_mocap")) as srv:
        e = srv.endpoints[0]
        socks = _sockets(300)
        try:
            for k, s in enumerate(socks):
                s.sendto(b"sub", e.mocap_address)
                s.sendto(b"sub", e.truth_address)
                if k % 20 == 19:
                    time.sleep(0.05)  # not faster than the loop drains the socket
            deadline = time.monotonic() + 20.0
            while e.subscribers < e.max_subscribers or not e.refused_subscribers:
                assert time.monotonic() < deadline, (e.subscribers, e.refused_subscribers)
                time.sleep(0.05)
            time.sleep(0.3)
            assert e.subscribers == e.max_subscribers
            assert len(e._truth_subscribers) == e.max_subscribers
            # the ones let in still get their poses
            socks[0].settimeout(5.0)
            assert len(socks[0].recv(256)) > 0
        finally:
            for s in socks:
                s.close()


def test_udp_publisher_caps_its_subscribers():
    pub = UdpPublisher("baro", max_subscribers=8).start()
    socks = _sockets(20)
    try:
        for s in socks:
            s.sendto(b"sub", pub.address)
        time.sleep(0.2)
        pub.serve_requests()
        assert len(pub.subscribers) == 8 and pub.refused == 12
    finally:
        for s in socks:
            s.close()
        pub.close()


def test_video_connections_are_capped_and_threads_bounded():
    video = VideoHttpServer(max_clients=16).start()
    threads_before = threading.active_count()
    socks = _sockets(120, socket.SOCK_STREAM)
    try:
        for s in socks:
            s.connect(video.address)
            s.sendall(b"GET /video.pgm HTTP/1.0\r\n\r\n")
        deadline = time.monotonic() + 10.0
        while video.refused < 120 - 16:
            assert time.monotonic() < deadline, video.refused
            time.sleep(0.05)
        assert threading.active_count() - threads_before <= 16
        socks[-1].settimeout(5.0)
        assert socks[-1].recv(64).startswith(b"HTTP/1.0 503")  # the last one was turned away
    finally:
        for s in socks:
            s.close()
        video.close()


def test_close_with_stalled_depth_clients_is_quick():
    pub = TcpFramePublisher("depth", max_clients=40).start()
    socks = _sockets(30, socket.SOCK_STREAM)
    frame = np.zeros(640 * 480 * 2, np.uint8).tobytes()
    try:
        for s in socks:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            s.connect(pub.address)  # and never read
        deadline = time.monotonic() + 10.0
        while pub.clients < 30:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        for _ in range(6):  # enough to fill every socket buffer: each sender blocks
            pub.publish(frame)
            time.sleep(0.05)
        t0 = time.monotonic()
        pub.close()
        took = time.monotonic() - t0
    finally:
        for s in socks:
            s.close()
    assert took < 10.0, f"close took {took:.1f} s with 30 stalled clients (was ~1 s each)"
    assert all(not th.is_alive() for th in pub._threads)


@pytest.mark.parametrize("limit", [4])
def test_depth_connections_beyond_the_cap_are_closed(limit):
    pub = TcpFramePublisher("depth", max_clients=limit).start()
    socks = _sockets(limit + 3, socket.SOCK_STREAM)
    try:
        for s in socks:
            s.connect(pub.address)
        deadline = time.monotonic() + 10.0
        while pub.refused < 3:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert pub.clients == limit
    finally:
        for s in socks:
            s.close()
        pub.close()
