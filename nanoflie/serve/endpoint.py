"""One served vehicle of ``nanoflie serve``: its CRTP peer and its side streams.

:class:`VehicleEndpoint` wires one :class:`~nanoflie.sim.crazyflie.SimCrazyflie` to the
network: a :class:`~nanoflie.crtp.peer.CrtpPeer` with a
:class:`~nanoflie.serve.sim_bridge.SimFirmwareBridge` (holding serve's lock), the mocap
stream (``port + 100``, the scenario's rate, lag, noise and dropouts), the exact ground truth
at :data:`TRUTH_HZ` (``port + 200``) and the sensor streams (:mod:`nanoflie.serve.sensors`).
:class:`nanoflie.serve.server.SimServer` steps the world and calls it at every event; a swarm has
one endpoint per vehicle, on consecutive CRTP ports.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from nanoflie.core.errors import LinkError
from nanoflie.crtp.peer import CrtpPeer, PeerOptions
from nanoflie.hardware.mocap import MOCAP_PORT_OFFSET, encode_sample
from nanoflie.scenario import Scenario
from nanoflie.serve.publishers import MAX_SUBSCRIBERS
from nanoflie.serve.sensors import ServeSensors
from nanoflie.serve.sim_bridge import SimFirmwareBridge
from nanoflie.sim.mocap import MocapSource
from nanoflie.sim.options import MocapOptions
from nanoflie.wire.side_streams import PORT_OFFSETS, side_ports

logger = logging.getLogger(__name__)

TRUTH_PORT_OFFSET = PORT_OFFSETS["truth"]
TRUTH_HZ = 100.0  # the ground-truth stream's rate, as the flight loop's log


class VehicleEndpoint:
    """The network side of one served vehicle (module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        vehicle: Any,
        rngs: Any,
        lock: threading.RLock,
        host: str,
        ports: tuple[int, int | None, int | None],  # CRTP, mocap, truth (None: the default)
        peer_options: PeerOptions,
        subscription_timeout_s: float,
        unix_of: Callable[[float], float],
        max_subscribers: int = MAX_SUBSCRIBERS,
    ):
        self.scenario, self.vehicle, self.host = scenario, vehicle, host
        self.bridge = SimFirmwareBridge(vehicle, lock)
        self._port_req, self._mocap_port_req, self._truth_port_req = ports
        self.peer = CrtpPeer(self.bridge, host, self._port_req, peer_options)
        self._timeout_s = subscription_timeout_s
        self._unix_of = unix_of
        mo = scenario.pose_source.mocap
        if scenario.pose_source.kind == "truth":
            mo = replace(MocapOptions(), lag_s=0.0, noise_std_m=0.0, noise_yaw_deg=0.0)
        self.mocap = MocapSource(mo, rngs.pose, vehicle.truth_pose)
        self.sensors = ServeSensors(scenario, vehicle, rngs, host, unix_of)
        self._mocap_sock: socket.socket | None = None
        self._truth_sock: socket.socket | None = None
        self._subscribers: dict[tuple[str, int], float] = {}
        self._truth_subscribers: dict[tuple[str, int], float] = {}
        self._seq = 0
        self.max_subscribers = max_subscribers  # per stream: the loop's thread sends to each
        self.refused_subscribers = 0
        self._next_refusal_log = 1
        self._next_truth_t = 0.0
        self.mocap_sent = 0
        self.truth_sent = 0

    # -- life cycle ------------------------------------------------------------------------
    @property
    def uri(self) -> str:
        return self.peer.uri

    @property
    def mocap_address(self) -> tuple[str, int]:
        if self._mocap_sock is None:
            raise LinkError("the server is not started; call start() first")
        return self._mocap_sock.getsockname()

    @property
    def truth_address(self) -> tuple[str, int]:
        if self._truth_sock is None:
            raise LinkError("the server is not started; call start() first")
        return self._truth_sock.getsockname()

    @property
    def started(self) -> bool:
        return self._mocap_sock is not None

    def start(self) -> VehicleEndpoint:
        self.peer.start()
        socks = []
        for what, req, offset in (
            ("mocap", self._mocap_port_req, MOCAP_PORT_OFFSET),
            ("truth", self._truth_port_req, TRUTH_PORT_OFFSET),
        ):
            port = req if req is not None else (self.peer.port + offset if self._port_req else 0)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((self.host, port))
            except OSError as exc:
                for s in (*socks, sock):
                    s.close()
                self.peer.stop()
                raise LinkError(
                    f"cannot bind the {what} stream to {self.host}:{port} ({exc}); "
                    f"pass another {what} port (--{what}-port) or 0 for a free one"
                ) from exc
            sock.setblocking(False)
            socks.append(sock)
        self._mocap_sock, self._truth_sock = socks
        try:
            self.sensors.start(side_ports(self.peer.port if self._port_req else 0))
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self.peer.stop()
        self.sensors.close()
        for sock in (self._mocap_sock, self._truth_sock):
            if sock is not None:
                sock.close()
        self._mocap_sock = self._truth_sock = None

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)

    # -- the loop's side -------------------------------------------------------------------
    def next_event_t(self) -> float:
        """The next mocap sample or sensor event (sim time)."""
        return min(self.mocap.next_sample_t, self.sensors.next_event_t())

    def next_wake_t(self) -> float:
        """When the loop must run again for this vehicle: also the next mocap arrival."""
        return min(
            self.mocap.next_arrival_t(), self.mocap.next_sample_t, self.sensors.next_event_t()
        )

    def tick(self, t: float) -> None:
        """Under serve's lock, at sim time ``t``: a due mocap sample, the sensor events."""
        if t >= self.mocap.next_sample_t - 1e-9:
            self.mocap.sample()
        self.sensors.tick(t)

    def send(self, t: float) -> None:
        """Outside the lock: the mocap poses that arrived by ``t`` and a due truth sample."""
        self._send_poses(t)
        self._send_truth()

    def _send_poses(self, t_now: float) -> None:
        poses = self.mocap.poses(t_now)
        if not poses or self._mocap_sock is None:
            return
        now = time.monotonic()
        self._subscribers = {
            a: t for a, t in self._subscribers.items() if now - t < self._timeout_s
        }
        for pose in poses:
            data = encode_sample(
                self._seq, pose.t, self._unix_of(pose.t), pose.p_BinW, pose.q_WtoB_wxyz
            )
            self._seq += 1
            for addr in self._subscribers:
                try:
                    self._mocap_sock.sendto(data, addr)
                    self.mocap_sent += 1
                except OSError as exc:
                    logger.debug("mocap send to %s failed: %r", addr, exc)

    def _send_truth(self) -> None:
        v = self.vehicle
        if self._truth_sock is None or v.t < self._next_truth_t - 1e-9:
            return
        period = 1.0 / TRUTH_HZ
        self._next_truth_t = (math.floor(v.t / period + 1e-6) + 1) * period
        if not self._truth_subscribers:
            return
        t, p, q = v.truth_pose()
        data = encode_sample(self.truth_sent, t, self._unix_of(t), p, q)
        self.truth_sent += 1
        for addr in list(self._truth_subscribers):
            try:
                self._truth_sock.sendto(data, addr)
            except OSError as exc:
                logger.debug("truth send to %s failed: %r", addr, exc)

    def serve_requests(self) -> None:
        """New and renewed subscriptions to the mocap and truth streams, at most
        ``max_subscribers`` each (the sends run on the simulation's thread; the sockets are
        non-blocking, so a subscriber that does not read costs a failed send, never a wait)."""
        now = time.monotonic()
        self._subscribers = {
            a: t for a, t in self._subscribers.items() if now - t < self._timeout_s
        }
        self._truth_subscribers = {
            a: t for a, t in self._truth_subscribers.items() if now - t < self._timeout_s
        }
        for sock, subs in ((self._mocap_sock, self._subscribers),
                           (self._truth_sock, self._truth_subscribers)):
            refused = _serve_requests(sock, subs, self.max_subscribers)
            self.refused_subscribers += refused
            if refused and self.refused_subscribers >= self._next_refusal_log:
                self._next_refusal_log = 10 * self.refused_subscribers  # 1, 10+, 100+, ...
                logger.warning("%d subscribers on udp %s:%d already; %d refused so far",
                               self.max_subscribers, *sock.getsockname()[:2],
                               self.refused_subscribers)


def _serve_requests(sock: socket.socket | None, subscribers: dict, limit: int) -> int:
    """Take the pending subscription datagrams; returns how many were refused (full)."""
    refused = 0
    if sock is None:
        return refused
    while True:
        readable, _, _ = select.select([sock], [], [], 0.0)
        if not readable:
            return refused
        try:
            _, addr = sock.recvfrom(256)
        except (BlockingIOError, InterruptedError):
            return refused
        except OSError:
            continue
        if addr not in subscribers:
            if len(subscribers) >= limit:
                refused += 1
                continue
            logger.info("subscriber %s:%d on %s:%d", *addr, *sock.getsockname())
        subscribers[addr] = time.monotonic()
