"""``nanoflie serve``: a simulated Crazyflie on the wall clock, for cflib and cfclient.

:class:`SimServer` builds the scenario's world and :class:`~nanoflie.sim.crazyflie.SimCrazyflie`,
starts a :class:`~nanoflie.crtp.peer.CrtpPeer` with a
:class:`~nanoflie.serve.sim_bridge.SimFirmwareBridge`, and steps the vehicle to the wall
clock (``step_until(elapsed)`` every ``tick_s``, holding the bridge's lock). It also streams
the ground-truth pose as motion capture, with the scenario's mocap rate, lag, noise and
dropouts, on UDP ``port + 100`` (the format is in :mod:`nanoflie.hardware.mocap`), and
the exact ground truth (no lag, no noise) at :data:`TRUTH_HZ` in the same format on
``port + 200`` (``--truth-port``), for clients that score a hardware-in-the-loop flight.
The per-vehicle side is :class:`~nanoflie.serve.endpoint.VehicleEndpoint`.

``--count N`` flies N vehicles in one world (:func:`build_vehicles`, stepped together by
:class:`~nanoflie.sim.swarm.SwarmStepper` with the inter-vehicle
:class:`~nanoflie.sim.downwash.Downwash`), on CRTP ports ``port .. port + N - 1``, each with its
own side streams (docs/models.md, "Swarms"); ``--count 1`` is the one-vehicle server, bit for bit.

Usage::

    nanoflie serve hover_mocap --port 19850
    # then, in another process: SyncCrazyflie("udp://127.0.0.1:19850")
    nanoflie serve serve_cf2 --count 3
    # then: Swarm(["udp://127.0.0.1:19850", "udp://127.0.0.1:19851", "udp://127.0.0.1:19852"])

or from Python (a thread, a stop event)::

    server = SimServer(load_scenario("hover_mocap"), port=0).start()
    threading.Thread(target=server.run, args=(stop,)).start()
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import LinkError, ScenarioError
from nanoflie.core.rng import RandomStreams
from nanoflie.crtp.peer import DEFAULT_PORT, PeerOptions
from nanoflie.flight.assemble import build_swarm, scenario_world, swarm_starts
from nanoflie.flight.assemble import build_vehicle as assemble_vehicle
from nanoflie.hardware.mocap import MOCAP_PORT_OFFSET
from nanoflie.pose_sources import source_factory
from nanoflie.scenario import Scenario, load_scenario
from nanoflie.serve.endpoint import TRUTH_HZ, TRUTH_PORT_OFFSET, VehicleEndpoint
from nanoflie.serve.sensors import SensorStreamStats
from nanoflie.sim.downwash import Downwash, DownwashOptions
from nanoflie.sim.swarm import SwarmStepper
from nanoflie.wire.side_streams import PORT_OFFSETS, PORT_STRIDE

logger = logging.getLogger(__name__)

__all__ = ["TRUTH_HZ", "TRUTH_PORT_OFFSET", "ServeOptions", "ServeStats", "SimServer", "serve"]
MAX_COUNT = PORT_STRIDE  # more vehicles on consecutive ports would reach the next stream's
SWARM_SOURCES = ("mocap", "truth", "vislam")  # the Kinect tracks one vehicle


@dataclass(frozen=True)
class ServeOptions:
    tick_s: float = bounded(0.005, 0.001, 0.1, "wall-clock stepping period")
    max_catch_up_s: float = bounded(0.25, 0.01, 10.0, "further behind: skip ahead, warn")
    subscription_timeout_s: float = bounded(5.0, 0.1, 600.0, "mocap subscriber expiry")
    max_subscribers: int = bounded(64, 1, 4096, "per mocap or truth stream, per vehicle")
    peer: PeerOptions = bounded(PeerOptions())
    spacing_m: float = bounded(0.5, 0.1, 5.0, "a swarm's start line, along world y")
    downwash: DownwashOptions = bounded(DownwashOptions())  # between a swarm's vehicles


@dataclass(frozen=True)
class ServeStats:
    sim_time_s: float
    wall_s: float
    mocap_sent: int
    mocap_subscribers: int
    max_step_lag_s: float  # largest wall-minus-sim lag seen after a tick
    skipped_s: float  # sim time skipped because stepping fell too far behind
    frames_dropped: int = 0  # camera and depth frames not rendered: the renderer was behind
    sensors: SensorStreamStats | None = None  # the sensor streams (nanoflie.serve.sensors)


def build_vehicle(sc: Scenario, seed: int | None = None):
    """The scenario's world and vehicle, as :func:`nanoflie.flight.sim.fly` builds them."""
    rngs = RandomStreams.spawn(sc.seed if seed is None else seed)
    world = scenario_world(sc, source_factory(sc.pose_source.kind))  # the Kinect, if it flies one
    return assemble_vehicle(sc, world, rngs), rngs


def build_vehicles(sc: Scenario, count: int, seed: int | None = None, spacing_m: float = 0.5):
    """``count`` vehicles of the scenario in one world, on a line along y centred on
    ``world.start_p``, and their random streams: the first vehicle's are a one-vehicle
    serve's, the others' are spawned from ``(seed, k)``."""
    if not 1 <= count <= MAX_COUNT:
        raise ScenarioError(f"must be 1 .. {MAX_COUNT}, got {count}", key="--count")
    kind = sc.pose_source.kind
    if count > 1 and kind not in SWARM_SOURCES:
        raise ScenarioError(f"a swarm (--count {count}) flies pose sources "
                            f"{', '.join(SWARM_SOURCES)}, not {kind}", key="pose_source.kind")
    base = sc.seed if seed is None else seed
    streams = [RandomStreams.spawn(base)] + [
        RandomStreams.spawn(np.random.SeedSequence(base, spawn_key=(0x5357, k)))
        for k in range(1, count)
    ]
    starts = swarm_starts(sc.world.start_p, count, spacing_m)
    return build_swarm(sc, starts, streams, source_factory(kind)), streams


class SimServer:
    """Simulated Crazyflies served over CRTP/UDP, with their side streams.

    ``count`` vehicles fly in one world (:func:`nanoflie.flight.assemble.build_swarm`, one shared
    ``mj_step``, one lock), on consecutive CRTP ports from ``port`` (and mocap and truth ports
    from ``mocap_port`` / ``truth_port`` when given). ``vehicle``, ``bridge``, ``uri``, ... name
    the first; ``endpoints[k]`` each vehicle's network side.
    """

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
        count: int = 1,
    ):
        self.scenario = scenario
        self.options = o = options or ServeOptions()
        self.realtime = realtime
        self.host = host
        if count == 1:
            vehicle, rngs = build_vehicle(scenario, seed)
            self.vehicles, streams = [vehicle], [rngs]
            self.stepper = vehicle
        else:
            self.vehicles, streams = build_vehicles(scenario, count, seed, o.spacing_m)
            self.stepper = SwarmStepper(self.vehicles, Downwash(self.vehicles, o.downwash))
        for v in self.vehicles:  # served state is read directly: unread telemetry would pile
            v.stop_telemetry()  # up in the radio's downlink queue, ~0.1 MB per second
        self.lock = threading.RLock()
        self.endpoints = [
            VehicleEndpoint(
                scenario, v, rs, self.lock, host,
                tuple(None if p is None else (p + k if p else 0)
                      for p in (port, mocap_port, truth_port)),
                o.peer, o.subscription_timeout_s, self._unix_of, o.max_subscribers,
            )
            for k, (v, rs) in enumerate(zip(self.vehicles, streams, strict=True))
        ]
        self._wall0: float | None = None
        self._unix0 = 0.0
        self.max_step_lag_s = 0.0
        self.skipped_s = 0.0
        self._sim_offset = 0.0  # sim time minus wall elapsed, after skips
        self._last_skip_warning = -math.inf
        self.faults: dict[str, int] = {}  # exceptions while stepping, by type

    def _unix_of(self, t: float) -> float:
        """Sim time ``t`` on this host's wall clock (``time.time()``): now, less how long ago
        ``t`` was on the monotonic clock the loop paces by. Read afresh at each call, so a
        wall-clock adjustment since the start (NTP) does not shift the stamps."""
        if self._wall0 is None:
            return self._unix0 + t - self._sim_offset
        ago = time.monotonic() - self._wall0 + self._sim_offset - t
        return time.time() - ago

    # -- the first vehicle, by the names of a one-vehicle server ------------------------------
    vehicle = property(lambda self: self.vehicles[0])
    bridge = property(lambda self: self.endpoints[0].bridge)
    peer = property(lambda self: self.endpoints[0].peer)
    mocap = property(lambda self: self.endpoints[0].mocap)
    sensors = property(lambda self: self.endpoints[0].sensors)
    uri = property(lambda self: self.endpoints[0].uri)
    mocap_address = property(lambda self: self.endpoints[0].mocap_address)
    truth_address = property(lambda self: self.endpoints[0].truth_address)
    mocap_sent = property(lambda self: sum(e.mocap_sent for e in self.endpoints))
    truth_sent = property(lambda self: sum(e.truth_sent for e in self.endpoints))

    @property
    def uris(self) -> list[str]:
        return [e.uri for e in self.endpoints]

    # -- life cycle ------------------------------------------------------------------------
    def start(self) -> SimServer:
        try:
            for e in self.endpoints:
                e.start()
        except BaseException:
            self.close()
            raise
        for e in self.endpoints:
            logger.info("serving %s on %s, mocap on udp %s:%d",
                        self.scenario.name, e.uri, *e.mocap_address)
        return self

    def close(self) -> None:
        for e in self.endpoints:
            e.close()

    def __enter__(self) -> SimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stats(self) -> ServeStats:
        wall = 0.0 if self._wall0 is None else time.monotonic() - self._wall0
        e0 = self.endpoints[0]
        return ServeStats(self.vehicle.t, wall, self.mocap_sent,
                          sum(e.subscribers for e in self.endpoints),
                          self.max_step_lag_s, self.skipped_s,
                          sum(e.sensors.frames_dropped for e in self.endpoints),
                          e0.sensors.stats() if e0.sensors.enabled else None)

    # -- the loop ----------------------------------------------------------------------------
    def run(
        self, stop_event: threading.Event | None = None, duration_s: float | None = None
    ) -> None:
        """Step until ``stop_event`` is set or ``duration_s`` of sim time passed."""
        if not all(e.started for e in self.endpoints):
            raise LinkError("call start() before run()")
        stop = stop_event or threading.Event()
        tick = self.options.tick_s
        v = self.stepper
        if self.realtime and v.t == 0.0:  # the first tick loads the compiled kernels (and the
            self._advance(tick)  # first render): step it before the wall clock starts
            self._sim_offset += v.t
        self._wall0 = time.monotonic()
        self._unix0 = time.time()
        while not stop.is_set():
            if duration_s is not None and v.t >= duration_s - 1e-9:
                break
            target = self._target_time(tick)
            if duration_s is not None:
                target = min(target, duration_s)
            self._advance(target)
            for e in self.endpoints:
                e.serve_requests()
            if self.realtime:
                self._sleep_until_next(tick, stop)

    def _target_time(self, tick: float) -> float:
        v = self.stepper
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
        """Step to ``target``, stopping at each mocap sample and sending due arrivals.

        An exception while stepping (which no client input should cause: the firmware's
        inputs are guarded, and its tick stops the motors on a fault) is logged with its
        traceback once per type and counted in ``faults``; the loop goes on with the next
        tick, so one bad step never takes the server and its clients down."""
        v = self.stepper
        eps = self.endpoints
        while True:
            t_next = min(min(e.next_event_t() for e in eps), target)
            try:
                with self.lock:
                    if t_next > v.t + 0.5 * v.dt:
                        v.step_until(t_next)
                    for e in eps:
                        e.tick(v.t)
            except Exception as exc:  # the server must outlive any one step
                self._fault(exc)
                return
            for e in eps:
                e.send(v.t)
            if t_next >= target - 1e-12:
                break
        if self.realtime and self._wall0 is not None:
            lag = time.monotonic() - self._wall0 + self._sim_offset - v.t
            self.max_step_lag_s = max(self.max_step_lag_s, lag)

    def _fault(self, exc: Exception) -> None:
        name = type(exc).__name__
        self.faults[name] = self.faults.get(name, 0) + 1
        if self.faults[name] == 1:
            logger.error("serve: stepping raised %s at sim t=%.3f s; serving on (further %s "
                         "are counted, not logged)", name, self.stepper.t, name, exc_info=exc)

    def _sleep_until_next(self, tick: float, stop: threading.Event) -> None:
        assert self._wall0 is not None
        now_sim = time.monotonic() - self._wall0 + self._sim_offset
        wake = min(self.stepper.t + tick, min(e.next_wake_t() for e in self.endpoints))
        wait = max(0.0, wake - now_sim)
        if wait > 0.0:
            stop.wait(min(wait, tick))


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
    count: int = 1,
    options: ServeOptions | None = None,
) -> ServeStats:
    """Serve ``scenario`` (``count`` vehicles) until ``stop_event``, ``duration_s`` or Ctrl-C;
    returns the stats."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    with SimServer(sc, host, port, mocap_port, realtime, seed, options, truth_port,
                   count) as server:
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
    p.add_argument("--count", type=int, default=1,
                   help="fly N vehicles in one world on ports PORT .. PORT + N - 1 (default 1)")
    p.add_argument("--spacing", type=float, default=ServeOptions.spacing_m,
                   help="a swarm's start line along world y, metres apart (default %(default)s)")
    p.add_argument("--no-downwash", action="store_true",
                   help="a swarm's vehicles do not blow on each other")
    return p


def check_ports(ns: argparse.Namespace) -> None:
    """``--port`` leaves room for the side streams (port + 100 .. port + 500) of ``--count``
    vehicles; ``--seed`` >= 0."""
    count = getattr(ns, "count", 1)
    if not 1 <= count <= MAX_COUNT:
        raise ScenarioError(f"must be 1 .. {MAX_COUNT}, got {count}", key="--count")
    top = 65535 - max(PORT_OFFSETS.values()) - (count - 1)
    if not 0 <= ns.port <= top:
        raise ScenarioError(f"{ns.port} is out of range; allowed: 0 (a free port) .. {top}, so "
                            f"that the side streams at port + {min(PORT_OFFSETS.values())} .. "
                            f"+ {max(PORT_OFFSETS.values())} fit", key="--port")
    for flag in ("mocap_port", "truth_port"):
        value = getattr(ns, flag, None)
        if value is not None and not 0 <= value <= 65536 - count:
            raise ScenarioError(f"{value} is out of range; allowed: 0 .. {65536 - count}",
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

    count = getattr(ns, "count", 1)

    def ready(server: SimServer) -> None:
        if count == 1:
            host, mport = server.mocap_address
            print(f"Serving {sc.name}: connect cflib to {server.uri} "
                  f"(mocap stream on udp {host}:{mport}, ground truth on udp "
                  f"{host}:{server.truth_address[1]}); Ctrl-C stops.", flush=True)
            for name, address in server.sensors.addresses().items():
                print(f"  {name} stream: {address}", flush=True)
            return
        print(f"Serving {count} x {sc.name} in one world: connect cflib's Swarm to "
              f"{', '.join(server.uris)}; Ctrl-C stops.", flush=True)
        for k, e in enumerate(server.endpoints):
            host, mport = e.mocap_address
            print(f"  vehicle {k}: {e.uri} (mocap udp {host}:{mport}, ground truth udp "
                  f"{host}:{e.truth_address[1]})", flush=True)
            for name, address in e.sensors.addresses().items():
                print(f"    {name} stream: {address}", flush=True)

    options = ServeOptions(spacing_m=getattr(ns, "spacing", ServeOptions.spacing_m),
                           downwash=DownwashOptions(enabled=not getattr(ns, "no_downwash", False)))
    stats = serve(sc, ns.host, ns.port, realtime=not getattr(ns, "fast", False),
                  duration_s=ns.duration, mocap_port=ns.mocap_port, seed=ns.seed, on_ready=ready,
                  truth_port=getattr(ns, "truth_port", None), count=count, options=options)
    print(f"served {stats.sim_time_s:.1f} s of sim time in {stats.wall_s:.1f} s; "
          f"{stats.mocap_sent} mocap samples sent", flush=True)
    if stats.sensors is not None:
        print(f"sensor frames published {stats.sensors.published}, {stats.frames_dropped} "
              f"dropped (renderer behind), render ms {stats.sensors.render_ms}, capture to "
              f"publication ms {stats.sensors.lag_ms}", flush=True)
    return 0
