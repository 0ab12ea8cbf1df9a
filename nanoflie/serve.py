"""``nanoflie serve``: a simulated Crazyflie on the wall clock, for cflib and cfclient.

:class:`SimServer` builds the scenario's world and :class:`~nanoflie.sim.crazyflie.SimCrazyflie`,
starts a :class:`~nanoflie.sim.crtp.peer.CrtpPeer` with a
:class:`~nanoflie.sim.crtp.sim_bridge.SimFirmwareBridge`, and steps the vehicle to the wall
clock (``step_until(elapsed)`` every ``tick_s``, holding the bridge's lock). It also streams
the ground-truth pose as motion capture, with the scenario's mocap rate, lag, noise and
dropouts, on UDP ``port + 100`` (the format is in :mod:`nanoflie.hardware.mocap`), and
the exact ground truth (no lag, no noise) at :data:`TRUTH_HZ` in the same format on
``port + 200`` (``--truth-port``), for clients that score a hardware-in-the-loop flight.

Usage::

    nanoflie serve hover_mocap --port 19850
    # then, in another process: SyncCrazyflie("udp://127.0.0.1:19850")

or from Python (a thread, a stop event)::

    server = SimServer(load_scenario("hover_mocap"), port=0).start()
    threading.Thread(target=server.run, args=(stop,)).start()
"""

from __future__ import annotations

import argparse
import logging
import math
import select
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from nanoflie.assemble import build_vehicle as assemble_vehicle
from nanoflie.assemble import scenario_world
from nanoflie.config import bounded
from nanoflie.errors import LinkError, ScenarioError
from nanoflie.hardware.mocap import MOCAP_PORT_OFFSET, encode_sample
from nanoflie.hardware.streams import PORT_OFFSETS, side_ports
from nanoflie.rng import RandomStreams
from nanoflie.scenario import Scenario, load_scenario
from nanoflie.serve_streams import SensorStreamStats, ServeSensors
from nanoflie.sim.crtp.peer import DEFAULT_PORT, CrtpPeer, PeerOptions
from nanoflie.sim.crtp.sim_bridge import SimFirmwareBridge
from nanoflie.sim.mocap import MocapOptions, MocapSource
from nanoflie.sources import source_factory

logger = logging.getLogger(__name__)

TRUTH_PORT_OFFSET = PORT_OFFSETS["truth"]
TRUTH_HZ = 100.0  # the ground-truth stream's rate, as the flight loop's log


@dataclass(frozen=True)
class ServeOptions:
    tick_s: float = bounded(0.005, 0.001, 0.1, "wall-clock stepping period")
    max_catch_up_s: float = bounded(0.25, 0.01, 10.0, "further behind: skip ahead, warn")
    subscription_timeout_s: float = bounded(5.0, 0.1, 600.0, "mocap subscriber expiry")
    peer: PeerOptions = bounded(PeerOptions())


@dataclass(frozen=True)
class ServeStats:
    sim_time_s: float
    wall_s: float
    mocap_sent: int
    mocap_subscribers: int
    max_step_lag_s: float  # largest wall-minus-sim lag seen after a tick
    skipped_s: float  # sim time skipped because stepping fell too far behind
    frames_dropped: int = 0  # camera and depth frames not rendered: the renderer was behind
    sensors: SensorStreamStats | None = None  # the sensor streams (nanoflie.serve_streams)


def build_vehicle(sc: Scenario, seed: int | None = None):
    """The scenario's world and vehicle, as :func:`nanoflie.flight.fly` builds them."""
    rngs = RandomStreams.spawn(sc.seed if seed is None else seed)
    world = scenario_world(sc, source_factory(sc.pose_source.kind))  # the Kinect, if it flies one
    return assemble_vehicle(sc, world, rngs), rngs


class SimServer:
    """A simulated Crazyflie served over CRTP/UDP, plus its mocap stream."""

    def __init__(
        self,
        scenario: Scenario,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        mocap_port: int | None = None,
        realtime: bool = True,
        seed: int | None = None,
        options: ServeOptions | None = None,
        truth_port: int | None = None,
    ):
        self.scenario = scenario
        self.options = options or ServeOptions()
        self.realtime = realtime
        self.host = host
        self.vehicle, rngs = build_vehicle(scenario, seed)
        self.lock = threading.RLock()
        self.bridge = SimFirmwareBridge(self.vehicle, self.lock)
        self.peer = CrtpPeer(self.bridge, host, port, self.options.peer)
        self._port_req = port
        self._mocap_port_req = mocap_port
        self._truth_port_req = truth_port
        self._truth_sock: socket.socket | None = None
        self._truth_subscribers: dict[tuple[str, int], float] = {}
        self._next_truth_t = 0.0
        self.truth_sent = 0
        mo = scenario.pose_source.mocap
        if scenario.pose_source.kind == "truth":
            mo = replace(MocapOptions(), lag_s=0.0, noise_std_m=0.0, noise_yaw_deg=0.0)
        self.mocap = MocapSource(mo, rngs.pose, self._truth)
        self.sensors = ServeSensors(scenario, self.vehicle, rngs, host,
                                    lambda t: self._unix0 + t - self._sim_offset)
        self._mocap_sock: socket.socket | None = None
        self._subscribers: dict[tuple[str, int], float] = {}
        self._seq = 0
        self._wall0: float | None = None
        self._unix0 = 0.0
        self.mocap_sent = 0
        self.max_step_lag_s = 0.0
        self.skipped_s = 0.0
        self._sim_offset = 0.0  # sim time minus wall elapsed, after skips
        self._last_skip_warning = -math.inf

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

    def start(self) -> SimServer:
        self.peer.start()
        socks = []
        for what, req, offset in (("mocap", self._mocap_port_req, MOCAP_PORT_OFFSET),
                                  ("truth", self._truth_port_req, TRUTH_PORT_OFFSET)):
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
        logger.info("serving %s on %s, mocap on udp %s:%d",
                    self.scenario.name, self.uri, *self.mocap_address)
        return self

    def close(self) -> None:
        self.peer.stop()
        self.sensors.close()
        for sock in (self._mocap_sock, self._truth_sock):
            if sock is not None:
                sock.close()
        self._mocap_sock = self._truth_sock = None

    def __enter__(self) -> SimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stats(self) -> ServeStats:
        wall = 0.0 if self._wall0 is None else time.monotonic() - self._wall0
        return ServeStats(self.vehicle.t, wall, self.mocap_sent, len(self._subscribers),
                          self.max_step_lag_s, self.skipped_s, self.sensors.frames_dropped,
                          self.sensors.stats() if self.sensors.enabled else None)

    # -- the loop ----------------------------------------------------------------------------
    def run(
        self, stop_event: threading.Event | None = None, duration_s: float | None = None
    ) -> None:
        """Step until ``stop_event`` is set or ``duration_s`` of sim time passed."""
        if self._mocap_sock is None:
            raise LinkError("call start() before run()")
        stop = stop_event or threading.Event()
        tick = self.options.tick_s
        self._wall0 = time.monotonic()
        self._unix0 = time.time()
        v = self.vehicle
        while not stop.is_set():
            if duration_s is not None and v.t >= duration_s - 1e-9:
                break
            target = self._target_time(tick)
            if duration_s is not None:
                target = min(target, duration_s)
            self._advance(target)
            self._serve_mocap_requests()
            if self.realtime:
                self._sleep_until_next(tick, stop)

    def _target_time(self, tick: float) -> float:
        v = self.vehicle
        if not self.realtime:
            return v.t + tick
        assert self._wall0 is not None
        target = time.monotonic() - self._wall0 + self._sim_offset
        lag = target - v.t
        if lag > self.options.max_catch_up_s:
            skip = lag - tick
            now = time.monotonic()
            if now - self._last_skip_warning > 5.0:  # at most one line per 5 s
                self._last_skip_warning = now
                logger.warning("serve: stepping fell %.0f ms behind the wall clock; skipping "
                               "ahead (%.2f s skipped so far)", lag * 1000.0, self.skipped_s + skip)
            self._sim_offset -= skip
            self.skipped_s += skip
            target -= skip
        return target

    def _advance(self, target: float) -> None:
        """Step to ``target``, stopping at each mocap sample and sending due arrivals."""
        v = self.vehicle
        src = self.mocap
        while True:
            t_next = min(src.next_sample_t, self.sensors.next_event_t(), target)
            with self.lock:
                if t_next > v.t + 0.5 * v.dt:
                    v.step_until(t_next)
                if v.t >= src.next_sample_t - 1e-9:
                    src.sample()
                self.sensors.tick(v.t)
            self._send_poses(v.t)
            self._send_truth()
            if t_next >= target - 1e-12:
                break
        if self.realtime and self._wall0 is not None:
            lag = time.monotonic() - self._wall0 + self._sim_offset - v.t
            self.max_step_lag_s = max(self.max_step_lag_s, lag)

    def _sleep_until_next(self, tick: float, stop: threading.Event) -> None:
        assert self._wall0 is not None
        now_sim = time.monotonic() - self._wall0 + self._sim_offset
        wake = min(self.vehicle.t + tick, self.mocap.next_arrival_t(), self.mocap.next_sample_t,
                   self.sensors.next_event_t())
        wait = max(0.0, wake - now_sim)
        if wait > 0.0:
            stop.wait(min(wait, tick))

    def _truth(self):
        return self.vehicle.truth_pose()

    def _send_poses(self, t_now: float) -> None:
        poses = self.mocap.poses(t_now)
        if not poses or self._mocap_sock is None:
            return
        now = time.monotonic()
        self._subscribers = {
            a: t for a, t in self._subscribers.items()
            if now - t < self.options.subscription_timeout_s
        }
        for pose in poses:
            t_unix = self._unix0 + pose.t - self._sim_offset
            data = encode_sample(self._seq, pose.t, t_unix, pose.p_BinW, pose.q_WtoB_wxyz)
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
        t, p, q = self._truth()
        data = encode_sample(self.truth_sent, t, self._unix0 + t - self._sim_offset, p, q)
        self.truth_sent += 1
        for addr in list(self._truth_subscribers):
            try:
                self._truth_sock.sendto(data, addr)
            except OSError as exc:
                logger.debug("truth send to %s failed: %r", addr, exc)

    def _serve_mocap_requests(self) -> None:
        self._serve_requests(self._mocap_sock, self._subscribers)
        now = time.monotonic()
        self._truth_subscribers = {
            a: t for a, t in self._truth_subscribers.items()
            if now - t < self.options.subscription_timeout_s
        }
        self._serve_requests(self._truth_sock, self._truth_subscribers)

    def _serve_requests(self, sock: socket.socket | None, subscribers: dict) -> None:
        if sock is None:
            return
        while True:
            readable, _, _ = select.select([sock], [], [], 0.0)
            if not readable:
                return
            try:
                _, addr = sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if addr not in subscribers:
                logger.info("subscriber %s:%d on %s:%d", *addr, *sock.getsockname())
            subscribers[addr] = time.monotonic()


def serve(
    scenario: Scenario | str,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    realtime: bool = True,
    duration_s: float | None = None,
    stop_event: threading.Event | None = None,
    mocap_port: int | None = None,
    seed: int | None = None,
    on_ready: Callable[[SimServer], None] | None = None,
    truth_port: int | None = None,
) -> ServeStats:
    """Serve ``scenario`` until ``stop_event``, ``duration_s`` or Ctrl-C; returns the stats."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    with SimServer(sc, host, port, mocap_port, realtime, seed, truth_port=truth_port) as server:
        if on_ready is not None:
            on_ready(server)
        try:
            server.run(stop_event, duration_s)
        except KeyboardInterrupt:
            logger.info("serve: interrupted, stopping")
        return server.stats()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nanoflie serve", description="serve a simulated Crazyflie over CRTP/UDP for cflib"
    )
    p.add_argument("scenario", help="a scenario name or YAML path")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"CRTP port (default {DEFAULT_PORT}; cflib scans 19850-19859)")
    p.add_argument("--mocap-port", type=int, default=None,
                   help=f"mocap stream port (default port + {MOCAP_PORT_OFFSET})")
    p.add_argument("--truth-port", type=int, default=None,
                   help=f"ground-truth stream port (default port + {TRUTH_PORT_OFFSET})")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value")
    p.add_argument("--fast", action="store_true", help="step as fast as possible, not real time")
    return p


def check_ports(ns: argparse.Namespace) -> None:
    """``--port`` leaves room for the side streams (port + 100 .. port + 500); ``--seed`` >= 0."""
    top = 65535 - max(PORT_OFFSETS.values())
    if not 0 <= ns.port <= top:
        raise ScenarioError(f"{ns.port} is out of range; allowed: 0 (a free port) .. {top}, so "
                            f"that the side streams at port + {min(PORT_OFFSETS.values())} .. "
                            f"+ {max(PORT_OFFSETS.values())} fit", key="--port")
    for flag in ("mocap_port", "truth_port"):
        value = getattr(ns, flag, None)
        if value is not None and not 0 <= value <= 65535:
            raise ScenarioError(f"{value} is out of range; allowed: 0 .. 65535",
                                key="--" + flag.replace("_", "-"))
    if getattr(ns, "seed", None) is not None and ns.seed < 0:
        raise ScenarioError(f"must be a non-negative integer, got {ns.seed}", key="--seed")


def main_serve(args: Sequence[str] | argparse.Namespace) -> int:
    """The ``nanoflie serve`` command: ``args`` is the argument list after ``serve`` (or a
    Namespace with the same fields). Returns the exit code."""
    if isinstance(args, argparse.Namespace):
        extra = getattr(args, "args", None)
        ns = build_parser().parse_args(list(extra)) if extra is not None else args
    else:
        ns = build_parser().parse_args(list(args))
    if ns.duration is not None and not (ns.duration > 0 and math.isfinite(ns.duration)):
        raise ScenarioError(f"--duration must be positive, got {ns.duration}", key="--duration")
    check_ports(ns)
    sc = load_scenario(ns.scenario, getattr(ns, "set", []) or [])

    def ready(server: SimServer) -> None:
        host, mport = server.mocap_address
        print(f"Serving {sc.name}: connect cflib to {server.uri} "
              f"(mocap stream on udp {host}:{mport}, ground truth on udp "
              f"{host}:{server.truth_address[1]}); Ctrl-C stops.", flush=True)
        for name, address in server.sensors.addresses().items():
            print(f"  {name} stream: {address}", flush=True)

    stats = serve(sc, ns.host, ns.port, realtime=not getattr(ns, "fast", False),
                  duration_s=ns.duration, mocap_port=ns.mocap_port, seed=ns.seed, on_ready=ready,
                  truth_port=getattr(ns, "truth_port", None))
    print(f"served {stats.sim_time_s:.1f} s of sim time in {stats.wall_s:.1f} s; "
          f"{stats.mocap_sent} mocap samples sent", flush=True)
    if stats.sensors is not None:
        print(f"sensor frames published {stats.sensors.published}, {stats.frames_dropped} "
              f"dropped (renderer behind), render ms {stats.sensors.render_ms}, capture to "
              f"publication ms {stats.sensors.lag_ms}", flush=True)
    return 0
