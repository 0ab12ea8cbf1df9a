"""Hardware in the loop: the flight loop of :mod:`nanoflie.flight` on the wall clock.

:func:`fly_vehicle` flies a scenario's mission on a Crazyflie reached through cflib
(:class:`~nanoflie.hardware.crazyflie.CflibVehicle`, ``radio://`` or ``udp://``), with the
same position controller (:func:`nanoflie.flight.make_controller`) fed by motion capture
(:class:`~nanoflie.hardware.mocap.UdpMocapSource`). Against ``nanoflie serve`` the mocap stream
(port + 100) carries the scenario's rate, lag and noise, and the ground-truth stream
(port + 101, exact pose at 100 Hz) gives the log that the metrics score. Without a truth stream
(``HilOptions.truth_port = -1``, as with a real Crazyflie) the mocap poses are logged as the
ground truth instead.

Time: flight time 0 is the moment the first pose arrived; every logged time stamp (poses,
telemetry, truth) is host monotonic time minus that origin. Setpoints go out at the
scenario's ``controller.setpoint_hz``; the controller steps on each arriving pose, as in the
simulated loop. After the mission the goal descends at ``land_speed_m_s`` to the start height
(not scored), then thrust 0 is sent and the link closed.

Latency (``result.source_diagnostics["latency"]``): the clock-sync estimate of the link
(offset, round trip, one-way delay), the age of each pose when the controller used it
(``now - measurement time``) and the part of that added beyond the scenario's mocap lag.

Observers see ``ctx.world = None`` (nothing to render) and ``ctx.vehicle`` the
:class:`CflibVehicle`; ``on_tick`` gets one call per ground-truth sample, with ``thrust_frac``
the commanded thrust over 65535 and ``pwm`` None.

Faults: a lost link (cflib, the adapter's watchdog) or a stalled mocap stream raises
:class:`~nanoflie.errors.LinkError`, after thrust 0 is sent when the link still allows it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any
from urllib.parse import urlparse

import numpy as np

from nanoflie.config import bounded
from nanoflie.errors import LinkError, ScenarioError
from nanoflie.flight import FlightLog, FlightResult, Timeline, _check, make_controller, spawn_rngs
from nanoflie.messages import Battery, PoseEstimate, Setpoint
from nanoflie.scenario import Scenario
from nanoflie.sources import FlightContext, FlightObserver

logger = logging.getLogger(__name__)

MOCAP_OFFSET = 100  # as nanoflie.hardware.mocap.MOCAP_PORT_OFFSET
TRUTH_OFFSET = 101  # as nanoflie.serve.TRUTH_PORT_OFFSET


@dataclass(frozen=True)
class HilOptions:
    """Where the poses come from and how the wall-clock loop behaves."""

    mocap_host: str = ""  # empty: the udp:// URI's host, else 127.0.0.1
    mocap_port: int = bounded(0, 0, 65535, "0: the udp:// URI's port + 100")
    truth_port: int = bounded(0, -1, 65535, "0: URI port + 101 for udp://; -1: no truth stream")
    poll_s: float = bounded(0.001, 0.0002, 0.05, "loop sleep while waiting for poses")
    first_pose_timeout_s: float = bounded(5.0, 0.1, 120.0, "wait for the streams to start")
    pose_timeout_s: float = bounded(0.5, 0.02, 10.0, "no pose this long in flight: abort")
    land_speed_m_s: float = bounded(0.5, 0.0, 5.0, "descend after the mission; 0: cut at once")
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


class _Streams:
    """The mocap and truth receivers, with times shifted to the flight clock."""

    def __init__(self, mocap_addr, truth_addr, clock: Callable[[], float]):
        from nanoflie.hardware.mocap import UdpMocapSource

        self.mocap = UdpMocapSource(*mocap_addr, clock=clock)
        self.truth = None if truth_addr is None else UdpMocapSource(*truth_addr, clock=clock)
        self.mocap_addr, self.truth_addr = mocap_addr, truth_addr

    def start(self) -> None:
        self.mocap.start()
        if self.truth is not None:
            self.truth.start()

    def close(self) -> None:
        self.mocap.close()
        if self.truth is not None:
            self.truth.close()


def _shift(pose: PoseEstimate, t0: float, source: str | None = None) -> PoseEstimate:
    t_rx = None if pose.t_receive is None else pose.t_receive - t0
    return replace(pose, t=pose.t - t0, t_receive=t_rx, source=source or pose.source)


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

    Raises LinkError when the link or the mocap stream is lost (thrust 0 is sent first when the
    link still works) and ScenarioError for a mission the wall-clock loop cannot fly.
    """
    from nanoflie.hardware.crazyflie import CflibOptions, CflibVehicle

    o = options or HilOptions()
    seed = sc.seed if seed is None else seed
    if sc.mission.until_battery_empty:
        raise ScenarioError(
            "until_battery_empty is not flown in the loop with hardware",
            key="mission.until_battery_empty",
        )
    mocap_addr, truth_addr = stream_addresses(uri, o)
    streams = _Streams(mocap_addr, truth_addr, clock)
    vehicle = CflibVehicle(uri, o.cflib or CflibOptions(baro_period_ms=100), clock=clock)
    observers = list(observers)
    result: FlightResult | None = None
    loop = None
    try:
        streams.start()
        vehicle.connect()
        loop = _Loop(sc, seed, vehicle, streams, o, observers, clock)
        result = loop.run(duration_s, progress)
    finally:
        try:
            if loop is not None and vehicle.link_error is None:
                loop.cut()
        finally:
            vehicle.close()
            streams.close()
            for obs in observers if loop is not None and loop.started else ():
                obs.finish(result)
    return result


class _Loop:
    """One wall-clock flight: pose -> controller -> setpoints, truth -> log."""

    def __init__(self, sc, seed, vehicle, streams: _Streams, o: HilOptions, observers, clock):
        self.sc, self.seed, self.vehicle, self.streams, self.o = sc, seed, vehicle, streams, o
        self.observers, self.clock = observers, clock
        self.controller = make_controller(sc)
        self.log = FlightLog()
        self.pose_age: list[float] = []
        self.loop_delay: list[float] = []
        self.sp_intervals: list[float] = []
        self.setpoints_sent = 0
        self.overruns = 0
        self.vbat = float("nan")
        self.last_thrust = 0
        self._latest_truth: tuple[float, np.ndarray, np.ndarray] | None = None
        self.started = False

    # -- the pieces ------------------------------------------------------------------------
    def _wait_first(self) -> PoseEstimate:
        s, o = self.streams, self.o
        t_wait = self.clock()
        first_truth = None
        first_pose = None
        while self.clock() - t_wait < o.first_pose_timeout_s:
            self.vehicle.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))  # keep the lock released
            self.vehicle.telemetry()
            poses = s.mocap.poses()
            if poses and first_pose is None:
                first_pose = poses[-1]
            if s.truth is not None:
                tp = s.truth.poses()
                if tp and first_truth is None:
                    first_truth = tp[-1]
            if first_pose is not None and (s.truth is None or first_truth is not None):
                return first_truth or first_pose
            time.sleep(0.01)
        missing = s.mocap_addr if first_pose is None else s.truth_addr
        raise LinkError(
            f"no pose stream at udp {missing[0]}:{missing[1]} within {o.first_pose_timeout_s} s; "
            "is `nanoflie serve` running (it streams mocap on port + 100 and the ground truth on "
            "port + 101), or set HilOptions.mocap_port / truth_port"
        )

    def cut(self) -> None:
        try:
            self.vehicle.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
        except LinkError:
            pass

    def run(self, duration_s, progress) -> FlightResult:
        sc, o, log, v = self.sc, self.o, self.log, self.vehicle
        ctx = FlightContext(sc, None, v, spawn_rngs(self.seed), self._truth_now, self.observers)
        self.started = True
        for obs in self.observers:
            obs.start(ctx)  # before the clock starts: a recorder may take seconds to open
        first = self._wait_first()  # drains the streams up to now
        t0 = self.clock()
        start_p = np.asarray(first.p_BinW, dtype=float)
        timeline = Timeline.from_scenario(sc, start_p)
        t_end = timeline.t_end if duration_s is None else min(duration_s, timeline.t_end)
        land_z = float(start_p[2])
        t_land = 0.0
        if o.land_speed_m_s > 0.0:
            z_end = float(timeline.goal(t_end).p_BinW[2])
            t_land = max(0.0, z_end - land_z) / o.land_speed_m_s
        lo, hi = _room_bounds(sc)
        stab = sc.stability
        lag_s = sc.pose_source.mocap.lag_s
        period = 1.0 / sc.controller.setpoint_hz
        next_sp = 0.0
        last_sp_wall = None
        setpoint = Setpoint(0.0, 0.0, 0.0, 0.0, 0)
        last_pose_t = 0.0
        failure = None
        next_progress = 0.0
        truth_src = self.streams.truth
        n_checked = 0  # log rows already checked for stability
        t = 0.0
        while True:
            now = self.clock()
            t = now - t0
            if t >= t_end + t_land:
                break
            landing = t >= t_end
            for obs in self.observers:
                if t >= obs.next_event_t() - 1e-9:
                    obs.advance(t)
            for raw in self.streams.mocap.poses():
                pose = _shift(raw, t0)
                last_pose_t = t
                log.estimates.append(pose)
                for obs in self.observers:
                    obs.on_pose(pose)
                if truth_src is None:
                    self._record(pose, timeline, landing)
                if t >= timeline.t_active and pose.valid and np.all(np.isfinite(pose.p_BinW)):
                    goal = timeline.goal(pose.t_receive if pose.t_receive is not None else t)
                    if landing:
                        goal = _landing_goal(goal, t - t_end, o.land_speed_m_s, land_z)
                    self.pose_age.append(self.clock() - raw.t)
                    self.loop_delay.append(now - raw.t_receive)
                    setpoint = self.controller.update(pose, goal)
                    self._terms()
            if t > timeline.t_active and t - last_pose_t > o.pose_timeout_s:
                a = self.streams.mocap_addr
                raise LinkError(
                    f"mocap stream from udp {a[0]}:{a[1]} stalled: no pose for "
                    f"{t - last_pose_t:.2f} s at flight time {t:.2f} s; motors cut"
                )
            for msg in self._telemetry(v, t0, t):
                if isinstance(msg, Battery):
                    self.vbat = msg.vbat_v
                for obs in self.observers:
                    obs.on_telemetry(msg)
            if t >= next_sp - 1e-9:
                next_sp += period
                if next_sp < t:  # the loop fell behind: resynchronise, do not burst
                    self.overruns += 1
                    next_sp = t + period
                sp = setpoint if t >= timeline.t_active else Setpoint(t, 0.0, 0.0, 0.0, 0)
                sp = Setpoint(t, sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
                self._send(sp, t)
                if last_sp_wall is not None:
                    self.sp_intervals.append(now - last_sp_wall)
                last_sp_wall = now
                for obs in self.observers:
                    obs.on_setpoint(sp)
            if truth_src is not None:
                for raw in truth_src.poses():
                    self._record(_shift(raw, t0, "truth"), timeline, landing)
            if len(log.t) > n_checked and t > timeline.t_active + 0.5 and not landing:
                n_checked = len(log.t)
                g = timeline.goal(log.t[-1])
                failure = _check(
                    log.p_gt[-1],
                    log.q_gt[-1],
                    g,
                    timeline.previous_goal(log.t[-1]),
                    lo,
                    hi,
                    stab,
                    log.t[-1] > timeline.t_ramp_end,
                )
                if failure:
                    logger.error("HIL flight of %s: %s; cutting the motors", sc.name, failure)
                    break
            if progress is not None and t >= next_progress:
                progress(min(t, t_end), t_end)
                next_progress = t + 1.0
            wake = min(next_sp, t + o.poll_s)
            delay = wake - (self.clock() - t0)
            if delay > 0.0:
                time.sleep(delay)
        if progress is not None:
            progress(min(t, t_end), t_end)
        self.cut()
        est = v.clock_estimate()
        diagnostics = {
            "uri": v.uri,
            "latency": {
                "clock_offset_s": est.offset_s,
                "link_rtt_ms": None if est.rtt_s is None else est.rtt_s * 1000.0,
                "link_one_way_ms": None if est.one_way_s is None else est.one_way_s * 1000.0,
                "pings": est.pings,
                "scenario_mocap_lag_ms": lag_s * 1000.0,
                "pose_age_ms": _percentiles_ms(self.pose_age),
                "extra_pose_age_ms": _percentiles_ms([a - lag_s for a in self.pose_age]),
                "loop_delay_ms": _percentiles_ms(self.loop_delay),
                "setpoint_interval_ms": _percentiles_ms(self.sp_intervals),
            },
            "setpoints_sent": self.setpoints_sent,
            "telemetry": dict(v.counts),
            "loop_overruns": self.overruns,
            "mocap": _stream_counts(self.streams.mocap),
            "truth": None if truth_src is None else _stream_counts(truth_src),
            "ground_truth": "served truth stream" if truth_src is not None else "mocap poses",
        }
        info = HilVehicleInfo(v.uri, float(v.downlink_B_s), v.connect_time_s, dict(v.counts))
        return FlightResult(
            scenario=sc,
            seed=self.seed,
            log=log,
            timeline=timeline,
            stable=failure is None,
            failure=failure,
            duration_s=min(t, t_end),
            wall_s=min(t, t_end),
            flight_time_s=None,
            estimator_name="mocap",
            vehicle=info,  # type: ignore[arg-type]
            source_diagnostics=diagnostics,
        )

    def _telemetry(self, v, t0: float, t: float) -> list[object]:
        try:
            msgs = v.telemetry()
        except LinkError as exc:
            raise LinkError(f"HIL flight of {self.sc.name} stopped at {t:.2f} s: {exc}") from exc
        return [replace(m, t=m.t - t0) if hasattr(m, "t") else m for m in msgs]

    def _send(self, sp: Setpoint, t: float) -> None:
        try:
            self.vehicle.send_setpoint(sp)
        except LinkError as exc:
            raise LinkError(f"HIL flight of {self.sc.name} stopped at {t:.2f} s: {exc}") from exc
        self.setpoints_sent += 1
        self.last_thrust = sp.thrust

    def _terms(self) -> None:
        terms = getattr(self.controller, "terms", None)
        if terms is None:
            return
        log = self.log
        log.terms_t.append(terms.t)
        for kind in ("p", "i", "d"):
            for axis, value in getattr(terms, kind).items():
                log.terms.setdefault(axis, {}).setdefault(kind, []).append(value)
        for obs in self.observers:
            obs.on_terms(terms)

    def _record(self, pose: PoseEstimate, timeline: Timeline, landing: bool) -> None:
        """One ground-truth log row at the pose's own measurement time."""
        log = self.log
        t = pose.t
        if log.t and t <= log.t[-1]:
            return  # out of order or repeated
        p, q = np.asarray(pose.p_BinW, float), np.asarray(pose.q_WtoB_wxyz, float)
        self._latest_truth = (t, p, q)
        g = timeline.goal(t)
        thrust_frac = self.last_thrust / 65535.0
        log.t.append(t)
        log.p_gt.append(p)
        log.q_gt.append(q)
        log.p_ref.append(g.p_BinW)
        log.record.append("none" if landing else timeline.record_kind(t))
        log.thrust_frac.append(thrust_frac)
        log.vbat.append(self.vbat)
        if self.observers:
            sample = {
                "p_gt": p,
                "q_gt": q,
                "p_ref": g.p_BinW,
                "thrust_frac": thrust_frac,
                "vbat": self.vbat,
                "pwm": None,
            }
            for obs in self.observers:
                obs.on_tick(t, sample)

    def _truth_now(self):
        if self._latest_truth is None:
            return 0.0, np.full(3, np.nan), np.array([1.0, 0.0, 0.0, 0.0])
        return self._latest_truth


def _landing_goal(goal, dt: float, speed: float, z_floor: float):
    from nanoflie.messages import Goal

    z = max(z_floor, float(goal.p_BinW[2]) - speed * dt)
    return Goal(np.array([goal.p_BinW[0], goal.p_BinW[1], z]), goal.yaw_rad)


def _room_bounds(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    from nanoflie.models import room_bounds

    return room_bounds(sc.world.room)


def _stream_counts(src) -> dict[str, int]:
    return {"received": src.received, "lost": src.lost, "malformed": src.malformed}
