"""Hardware in the loop: the one flight loop (:mod:`nanoflie.flight.loop`) on the wall clock.

:func:`fly_vehicle` flies a scenario's mission on a Crazyflie reached through cflib
(:class:`~nanoflie.hardware.crazyflie.CflibVehicle`, ``radio://`` or ``udp://``) with the same
loop, controller, pose-loss failsafe, stability check and log as a simulated flight; only the
clock (:class:`~nanoflie.flight.loop.WallClock`), the vehicle link (:class:`CflibLink`) and the
ground-truth feed differ. Poses come from the scenario's pose source built on hardware
streams: against ``nanoflie serve`` the mocap stream (port + 100) carries the scenario's
rate, lag and noise, and the ground-truth stream (port + 200, the exact pose at 100 Hz) gives
the rows the metrics score. Without a truth stream (``HilOptions.truth_port = -1``, as with a
real Crazyflie) the mocap poses are logged as the ground truth instead.

Time: flight time 0 is the moment the first pose arrived; every logged time stamp (poses,
telemetry, truth) is host monotonic time minus that origin. After the mission the goal
descends at ``land_speed_m_s`` to the start height (not scored), then thrust 0 is sent and
the link closed.

Latency (``result.source_diagnostics["latency"]``): the clock-sync estimate of the link
(offset, round trip, one-way delay), the age of each pose when the controller used it
(``now - measurement time``) and the part of that added beyond the scenario's mocap lag.

Observers see ``ctx.world = None`` (nothing to render) and ``ctx.vehicle`` the
:class:`CflibVehicle`; ``on_tick`` gets one call per ground-truth sample, with ``thrust_frac``
the commanded thrust over 65535 and ``pwm`` None.

Faults: poses that stop for ``controller.pose_timeout_s`` in flight get the failsafe of a
simulated flight (level, hold the mean thrust, land blind); a lost link (cflib, the adapter's
watchdog) raises :class:`~nanoflie.core.errors.LinkError`, after thrust 0 is sent when the link
still allows it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any
from urllib.parse import urlparse

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import LinkError, ScenarioError
from nanoflie.core.messages import PoseEstimate, Setpoint
from nanoflie.core.ports import TruthRow
from nanoflie.core.rng import RandomStreams
from nanoflie.flight.loop import ZERO, FlightLoop, FlightResult, LoopOptions, WallClock
from nanoflie.flight.mission import Timeline
from nanoflie.flight.sim import make_controller
from nanoflie.pose_sources import source_factory
from nanoflie.pose_sources.context import FlightContext, FlightObserver
from nanoflie.pose_sources.streams import SourceStreams
from nanoflie.scenario import Scenario
from nanoflie.wire.side_streams import PORT_OFFSETS

logger = logging.getLogger(__name__)

MOCAP_OFFSET = PORT_OFFSETS["mocap"]
TRUTH_OFFSET = PORT_OFFSETS["truth"]


@dataclass(frozen=True)
class HilOptions:
    """Where the poses come from and how the wall-clock loop behaves."""

    mocap_host: str = ""  # empty: the udp:// URI's host, else 127.0.0.1
    mocap_port: int = bounded(0, 0, 65535, "0: the udp:// URI's port + 100")
    truth_port: int = bounded(0, -1, 65535, "0: URI port + 200 for udp://; -1: no truth stream")
    poll_s: float = bounded(0.001, 0.0002, 0.05, "loop sleep while waiting for poses")
    first_pose_timeout_s: float = bounded(5.0, 0.1, 120.0, "wait for the streams to start")
    land_speed_m_s: float = bounded(0.5, 0.0, 5.0, "descend after the mission; 0: cut at once")
    video: str = ""  # the PAL video (device or URL); empty: the udp:// server's video stream
    depth: str = ""  # the depth stream, host:port; empty: the udp:// server's
    baro: str = ""  # the ground barometer stream, host:port; empty: the udp:// server's
    cflib: Any = None  # a CflibOptions; None: its defaults plus the barometer at 10 Hz


@dataclass
class HilVehicleInfo:
    """What ``outputs.compute_metrics`` reads from ``result.vehicle`` for a hardware flight."""

    uri: str
    downlink_bytes_s: float  # requested log downlink, B/s
    connect_time_s: float | None
    telemetry_counts: dict[str, int]
    motor_gain: list[float] = field(default_factory=list)  # unknown on hardware


Address = tuple[str, int]


def stream_addresses(uri: str, options: HilOptions) -> tuple[Address, Address | None]:
    """(mocap address, truth address or None) for ``uri`` and ``options``."""
    parsed = urlparse(uri)
    is_udp = parsed.scheme == "udp"
    host = options.mocap_host or (parsed.hostname if is_udp and parsed.hostname else "127.0.0.1")
    base = parsed.port if is_udp else None
    if options.mocap_port:
        mport = options.mocap_port
    elif base is not None:
        mport = base + MOCAP_OFFSET
    else:
        raise ScenarioError(
            f"{uri} is not a udp:// URI: set HilOptions.mocap_port to the mocap stream's port",
            key="--vehicle",
        )
    if options.truth_port > 0:
        truth: Address | None = (host, options.truth_port)
    elif options.truth_port == 0 and base is not None:
        truth = (host, base + TRUTH_OFFSET)
    else:
        truth = None
    return (host, mport), truth


def _percentiles_ms(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None, "mean": None}
    a = np.asarray(values) * 1000.0
    return {
        "p50": float(np.percentile(a, 50)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


class StreamTruth:
    """Ground-truth rows from a truth stream, at the samples' own times."""

    def __init__(self, stream):
        self.stream = stream
        self.latest: TruthRow | None = None

    def next_event_t(self) -> float:
        return float("inf")

    def rows(self, t: float) -> list[TruthRow]:
        rows = [_row(p) for p in self.stream.poll(t)]
        if rows:
            self.latest = rows[-1]
        return rows


class PoseTruth(FlightObserver):
    """Without a truth stream: the pose source's own poses are the ground-truth rows."""

    def __init__(self):
        self.pending: list[TruthRow] = []
        self.latest: TruthRow | None = None

    def on_pose(self, pose: PoseEstimate) -> None:
        self.pending.append(_row(pose))

    def next_event_t(self) -> float:
        return float("inf")

    def rows(self, t: float) -> list[TruthRow]:
        rows, self.pending = self.pending, []
        if rows:
            self.latest = rows[-1]
        return rows


def _row(pose: PoseEstimate) -> TruthRow:
    return pose.t, np.asarray(pose.p_BinW, float), np.asarray(pose.q_WtoB_wxyz, float)


class CflibLink:
    """The cflib vehicle as the loop's link: flight-time telemetry, counted setpoints."""

    telemetry_period_s = 0.0  # drain on every pass

    def __init__(self, vehicle, name: str, clock: Callable[[], float]):
        self.vehicle, self.name, self.clock = vehicle, name, clock
        self.t0 = 0.0
        self.setpoints_sent = 0
        self.last_thrust = 0
        self.sp_intervals: list[float] = []
        self._last_sp_wall: float | None = None

    def send(self, setpoint: Setpoint, t: float) -> None:
        try:
            self.vehicle.send_setpoint(setpoint)
        except LinkError as exc:
            raise LinkError(f"HIL flight of {self.name} stopped at {t:.2f} s: {exc}") from exc
        now = self.clock()
        if self._last_sp_wall is not None:
            self.sp_intervals.append(now - self._last_sp_wall)
        self._last_sp_wall = now
        self.setpoints_sent += 1
        self.last_thrust = setpoint.thrust

    def telemetry(self, t: float) -> list[object]:
        try:
            msgs = self.vehicle.telemetry()
        except LinkError as exc:
            raise LinkError(f"HIL flight of {self.name} stopped at {t:.2f} s: {exc}") from exc
        return [replace(m, t=m.t - self.t0) if hasattr(m, "t") else m for m in msgs]

    def status(self) -> tuple[float, float | None, Any]:
        return self.last_thrust / 65535.0, None, None

    def cut(self) -> None:
        try:
            self.vehicle.send_setpoint(ZERO)
        except LinkError:
            pass


@dataclass
class _Latency:
    """Pose age and loop delay at each controller step, for the diagnostics."""

    now: Callable[[], float]
    pose_age: list[float] = field(default_factory=list)
    loop_delay: list[float] = field(default_factory=list)

    def __call__(self, pose: PoseEstimate, t: float) -> None:
        self.pose_age.append(self.now() - pose.t)
        if pose.t_receive is not None:
            self.loop_delay.append(t - pose.t_receive)


class HardwareStreams:
    """The hardware streams of one flight: the pose source's, the truth stream, one origin.

    For ``udp://`` (``nanoflie serve``) every stream sits at its offset from the CRTP port
    (:func:`nanoflie.wire.side_streams.side_ports`); the scenario's pose source picks which it
    reads: motion capture for ``mocap``, the PAL video (and mocap for the start procedure, and
    the ground barometer) for ``vislam``, the depth stream for ``kinect``.
    """

    def __init__(self, sc: Scenario, uri: str, o: HilOptions, clock: Callable[[], float]):
        from nanoflie.hardware.stream_readers import MocapPoseStream

        mocap_addr, truth_addr = stream_addresses(uri, o)
        self.addresses = {"mocap": mocap_addr, "truth": truth_addr}
        self.mocap = MocapPoseStream(mocap_addr, clock)
        self.truth = None if truth_addr is None else MocapPoseStream(truth_addr, clock)
        self.source = _source_streams(sc, uri, o, clock, self.mocap)
        self.truth_is_mocap = sc.pose_source.kind in ("mocap", "truth")

    def all(self) -> list:
        s = self.source
        found = [self.mocap, self.truth, s.frames, s.depth, s.ground_baro]
        return [x for x in found if x is not None]

    def set_origin(self, t0: float) -> None:
        for s in self.all():
            s.t0 = t0

    def counts(self) -> dict[str, dict[str, int] | None]:
        out = {"mocap": dict(self.mocap.counts)}
        out["truth"] = None if self.truth is None else dict(self.truth.counts)
        for name in ("frames", "depth", "ground_baro"):
            stream = getattr(self.source, name)
            if stream is not None:
                out[name] = dict(stream.counts)
        return out

    def close(self) -> None:
        for s in self.all():
            s.close()


def _source_streams(sc: Scenario, uri: str, o: HilOptions, clock, mocap) -> SourceStreams:
    """The streams the scenario's pose source reads on hardware."""
    from nanoflie.hardware import stream_readers as readers
    from nanoflie.hardware.camera import VideoCaptureOptions
    from nanoflie.wire.side_streams import side_ports, video_url

    ps = sc.pose_source
    parsed = urlparse(uri)
    host = o.mocap_host or parsed.hostname or "127.0.0.1"
    ports = side_ports(parsed.port) if parsed.scheme == "udp" and parsed.port else None

    def side(name: str, given: str):
        if given:
            return given
        if ports is None:
            raise ScenarioError(
                f"pose source {ps.kind!r} over {uri} needs the {name} stream: "
                f"set HilOptions.{name}",
                key="--vehicle",
            )
        return video_url(host, ports["video"]) if name == "video" else (host, ports[name])

    if ps.kind in ("mocap", "truth"):
        return SourceStreams(mocap=mocap)
    if ps.kind == "kinect":
        depth = readers.DepthNetStream(_address(side("depth", o.depth)), clock)
        return SourceStreams(mocap=mocap if ps.kinect.control == "truth" else None, depth=depth)
    vo = ps.vislam
    cam = VideoCaptureOptions(fps=vo.camera.fps)
    frames = readers.VideoFrameStream(side("video", o.video), clock, options=cam)
    baro = readers.GroundBaroStream(_address(side("baro", o.baro)), clock)
    needs_mocap = vo.control_from == "mocap" or vo.bootstrap == "mocap"
    return SourceStreams(mocap=mocap if needs_mocap else None, frames=frames, ground_baro=baro)


def _address(value) -> Address:
    if isinstance(value, tuple):
        return value
    host, _, port = str(value).rpartition(":")
    return (host or "127.0.0.1", int(port))


def wait_for_streams(streams: HardwareStreams, link: CflibLink, timeout_s: float, clock):
    """Block until the pose (and truth) streams deliver; returns the flight-time origin.

    Zero setpoints go out meanwhile (they keep the commander's thrust lock released) and the
    telemetry is drained, so nothing stale reaches the flight.
    """
    t_wait = clock()
    waited = [s for s in (streams.mocap, streams.truth) if s is not None]
    while clock() - t_wait < timeout_s:
        link.vehicle.send_setpoint(ZERO)
        link.vehicle.telemetry()
        for s in waited:
            s.poll(0.0)  # before the origin: moves what arrived into the stream's queue
        if all(s.first_receive is not None for s in waited):
            return clock()
        time.sleep(0.01)
    missing = "mocap" if streams.mocap.first_receive is None else "truth"
    host, port = streams.addresses[missing]
    raise LinkError(
        f"no pose stream at udp {host}:{port} within {timeout_s} s; is `nanoflie serve` "
        "running (it streams mocap on port + 100 and the ground truth on port + 200), or set "
        "HilOptions.mocap_port / truth_port"
    )


def _start_pose(streams: HardwareStreams) -> PoseEstimate:
    """The newest pose before the origin (the truth stream's, else mocap's); the rest dropped."""
    first = streams.mocap.poll(0.0)
    if streams.truth is not None:
        first = streams.truth.poll(0.0) or first
    return first[-1]


def fly_vehicle(
    sc: Scenario,
    uri: str,
    seed: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    observers: list[FlightObserver] | tuple[FlightObserver, ...] = (),
    options: HilOptions | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> FlightResult:
    """Fly ``sc``'s mission on the Crazyflie at ``uri`` in real time; returns the log.

    Raises LinkError when the link is lost or a stream never starts (thrust 0 is sent first
    when the link still works) and ScenarioError for a mission the wall-clock loop cannot fly.
    """
    from nanoflie.hardware.crazyflie import CflibVehicle

    o = options or HilOptions()
    seed = sc.seed if seed is None else seed
    if sc.mission.until_battery_empty:
        raise ScenarioError(
            "until_battery_empty is not flown in the loop with hardware",
            key="mission.until_battery_empty",
        )
    vehicle = CflibVehicle(uri, o.cflib or _cflib_options(sc), clock=clock)
    link = CflibLink(vehicle, sc.name, clock)
    observers = list(observers)
    result: FlightResult | None = None
    streams: HardwareStreams | None = None
    started = False
    try:
        streams = HardwareStreams(sc, uri, o, clock)
        vehicle.connect()
        started = True
        result = _fly(sc, seed, duration_s, progress, observers, o, clock, streams, link)
    finally:
        try:
            if started and vehicle.link_error is None:
                link.cut()
        finally:
            vehicle.close()
            if streams is not None:
                streams.close()
            for obs in observers if started else ():
                obs.finish(result)
    return result


def _cflib_options(sc: Scenario):
    """cflib's log blocks at the scenario's telemetry rates (the barometer at least 10 Hz)."""
    from nanoflie.hardware.crazyflie import CflibOptions

    baro_hz = max(10.0, sc.vehicle.telemetry.baro_hz)
    return CflibOptions(baro_period_ms=int(round(100.0 / baro_hz)) * 10)


def _fly(sc, seed, duration_s, progress, observers, o, clock, streams: HardwareStreams, link):
    wall = WallClock(clock, o.poll_s)
    truth = StreamTruth(streams.truth) if streams.truth is not None else PoseTruth()

    def truth_now():
        if truth.latest is None:
            return 0.0, np.full(3, np.nan), np.array([1.0, 0.0, 0.0, 0.0])
        return truth.latest

    ctx = FlightContext(sc, None, link.vehicle, RandomStreams.spawn(seed), truth_now, observers)
    source = source_factory(sc.pose_source.kind)(ctx, streams.source)
    for obs in observers:
        obs.start(ctx)  # before the clock starts: a recorder may take seconds to open
    controller = _warmed_controller(sc)
    t0 = wait_for_streams(streams, link, o.first_pose_timeout_s, clock)
    wall.t0 = link.t0 = t0
    streams.set_origin(t0)
    start_p = np.asarray(_start_pose(streams).p_BinW, dtype=float)
    timeline = Timeline.from_scenario(sc, start_p)
    t_end = timeline.t_end if duration_s is None else min(duration_s, timeline.t_end)
    latency = _Latency(wall.now)
    loop_options = LoopOptions(
        t_end=t_end,
        land_speed_m_s=o.land_speed_m_s,
        land_z=float(start_p[2]),
        on_pose=latency,
        on_failure=lambda why: logger.error("HIL flight of %s: %s; cutting motors", sc.name, why),
    )
    loop_observers = observers + ([truth] if isinstance(truth, PoseTruth) else [])
    loop = FlightLoop(
        sc, timeline, wall, link, truth, source, controller, loop_observers, loop_options
    )
    try:
        t = loop.run(progress)
    finally:
        link.cut()
        diagnostics = source.diagnostics()
        source.close()
    v = link.vehicle
    info = HilVehicleInfo(v.uri, float(v.downlink_B_s), v.connect_time_s, dict(v.counts))
    diagnostics.update(_diagnostics(sc, link, streams, loop, latency))
    duration = min(t, t_end)
    return loop.result(seed, source, info, duration, duration, diagnostics)


def _warmed_controller(sc: Scenario):
    """The scenario's controller after one update and a reset: its first update loads the
    compiled PID kernels (a few hundred ms), which must not stall the wall-clock loop."""
    controller = make_controller(sc)
    p = np.asarray(sc.world.start_p, dtype=float)
    goal = Timeline.from_scenario(sc, p).goal(0.0)
    controller.update(PoseEstimate(0.0, p, np.array([1.0, 0.0, 0.0, 0.0]), "warm-up", True), goal)
    controller.reset()
    return controller


def _diagnostics(sc, link: CflibLink, streams: HardwareStreams, loop, latency) -> dict:
    est = link.vehicle.clock_estimate()
    lag_s = sc.pose_source.mocap.lag_s
    return {
        "uri": link.vehicle.uri,
        "latency": {
            "clock_offset_s": est.offset_s,
            "link_rtt_ms": None if est.rtt_s is None else est.rtt_s * 1000.0,
            "link_one_way_ms": None if est.one_way_s is None else est.one_way_s * 1000.0,
            "pings": est.pings,
            "scenario_mocap_lag_ms": lag_s * 1000.0,
            "pose_age_ms": _percentiles_ms(latency.pose_age),
            "extra_pose_age_ms": _percentiles_ms([a - lag_s for a in latency.pose_age]),
            "loop_delay_ms": _percentiles_ms(latency.loop_delay),
            "setpoint_interval_ms": _percentiles_ms(link.sp_intervals),
        },
        "setpoints_sent": link.setpoints_sent,
        "telemetry": dict(link.vehicle.counts),
        "loop_overruns": loop.overruns,
        "streams": streams.counts(),
        "mocap": streams.counts()["mocap"],
        "truth": streams.counts()["truth"],
        "ground_truth": "served truth stream" if streams.truth is not None else "mocap poses",
    }
