"""The one flight loop: pose source -> position controller -> setpoints, on any clock.

The loop is the same whether it flies the simulated vehicle on the sim clock or a Crazyflie
over cflib on the wall clock; what differs is handed in as four small parts:

* a :class:`Clock`: :class:`SimClock` steps the physics to the next event,
  :class:`WallClock` sleeps until it (or for ``poll_s``, whichever is sooner);
* a :class:`~nanoflie.core.ports.VehicleLink`: sends setpoints, drains telemetry and says what the
  motors do (:class:`SimLink` over :class:`~nanoflie.sim.crazyflie.SimCrazyflie`; the hardware link
  is in :mod:`nanoflie.flight.hil`);
* a :class:`~nanoflie.core.ports.TruthFeed`, the rows of the ground-truth log: the simulator's true
  pose at 100 Hz (:class:`SimTruth`), or a truth stream's samples at their own times
  (:mod:`nanoflie.flight.hil`);
* the pose source (:mod:`nanoflie.pose_sources`), built from simulated sensors or from hardware
  streams.

Each pass runs what is due, in this order: observers, poses (each valid pose steps the
controller), the setpoint stream (with the pose-loss failsafe of :mod:`nanoflie.flight.mission`),
telemetry, ground-truth rows with the stability check, progress. Then the clock waits for the
earliest next event. In simulation that order and the event times are what make a run
deterministic for a scenario and seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nanoflie.core.messages import Battery, PoseEstimate, Setpoint
from nanoflie.core.ports import (
    Clock,
    FlightSource,
    PositionController,
    TruthFeed,
    TruthRow,
    VehicleLink,
)
from nanoflie.flight.mission import PoseLossFailsafe, Timeline, check_stability, finite_pose
from nanoflie.pose_sources.context import FlightObserver
from nanoflie.scenario import Scenario

LOG_DT = 0.01  # the simulated ground-truth log and telemetry drain, 100 Hz
ZERO = Setpoint(0.0, 0.0, 0.0, 0.0, 0)




class SimClock:
    """The simulated vehicle's own time: waiting steps the physics."""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def now(self) -> float:
        return self.vehicle.t

    def wait_until(self, t_next: float) -> None:
        t, dt = self.vehicle.t, self.vehicle.dt
        steps = max(1, int(math.ceil((t_next - t) / dt - 1e-6)))
        self.vehicle.step_until(t + steps * dt)


class WallClock:
    """Host monotonic time since :meth:`start`; waiting sleeps, never longer than ``poll_s``."""

    def __init__(
        self,
        monotonic: Callable[[], float] = time.monotonic,
        poll_s: float = 0.001,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.monotonic, self.poll_s, self.sleep = monotonic, poll_s, sleep
        self.t0 = 0.0

    def start(self) -> float:
        self.t0 = self.monotonic()
        return self.t0

    def now(self) -> float:
        return self.monotonic() - self.t0

    def wait_until(self, t_next: float) -> None:
        now = self.now()
        delay = min(t_next, now + self.poll_s) - now
        if delay > 0.0:
            self.sleep(delay)


class SimLink:
    """The simulated vehicle as the loop's vehicle link."""

    telemetry_period_s = LOG_DT

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def send(self, setpoint: Setpoint, t: float) -> None:
        self.vehicle.send_setpoint(setpoint)

    def telemetry(self, t: float) -> list[object]:
        return list(self.vehicle.telemetry())

    def status(self) -> tuple[float, float, Any]:
        v = self.vehicle
        return v.thrust_fraction, v.battery.vbat, v.pwm


class SimTruth:
    """The simulator's true pose, sampled every :data:`LOG_DT`."""

    def __init__(self, truth: Callable[[], TruthRow]):
        self.truth = truth
        self.next_t = 0.0

    def next_event_t(self) -> float:
        return self.next_t

    def rows(self, t: float) -> list[TruthRow]:
        if t < self.next_t - 1e-9:
            return []
        self.next_t += LOG_DT
        _, p, q = self.truth()
        return [(t, p, q)]


@dataclass
class FlightLog:
    t: list[float] = field(default_factory=list)
    p_gt: list[np.ndarray] = field(default_factory=list)
    q_gt: list[np.ndarray] = field(default_factory=list)
    p_ref: list[np.ndarray] = field(default_factory=list)
    record: list[str] = field(default_factory=list)
    thrust_frac: list[float] = field(default_factory=list)
    vbat: list[float] = field(default_factory=list)
    estimates: list[PoseEstimate] = field(default_factory=list)
    terms_t: list[float] = field(default_factory=list)
    terms: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    setpoints: list[Setpoint] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "t": np.asarray(self.t),
            "p_gt": np.asarray(self.p_gt).reshape(-1, 3),
            "q_gt": np.asarray(self.q_gt).reshape(-1, 4),
            "p_ref": np.asarray(self.p_ref).reshape(-1, 3),
            "record": np.asarray(self.record),
            "thrust_frac": np.asarray(self.thrust_frac),
            "vbat": np.asarray(self.vbat),
        }


@dataclass
class FlightResult:
    scenario: Scenario
    seed: int
    log: FlightLog
    timeline: Timeline
    stable: bool
    failure: str | None
    duration_s: float
    wall_s: float
    flight_time_s: float | None
    estimator_name: str
    vehicle: Any  # the SimCrazyflie, or what a hardware flight knows of its vehicle
    source_diagnostics: dict = field(default_factory=dict)
    # Pose-loss failsafe episodes: (t_lost, t_back or None, "held" | "landed").
    pose_loss: list[tuple[float, float | None, str]] = field(default_factory=list)
    # The source's own estimator poses when it scores one apart from the poses it hands the
    # controller (the VI-SLAM, run open loop or bootstrapped on mocap); None otherwise.
    scored_estimates: list[PoseEstimate] | None = None

    @property
    def realtime_factor(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")


@dataclass
class LoopOptions:
    """How long to fly and what to do after the mission."""

    t_end: float  # the mission's end (or the requested duration)
    land_speed_m_s: float = 0.0  # > 0: descend to ``land_z`` after ``t_end`` (not scored)
    land_z: float = 0.0
    until_battery_empty: bool = False
    on_pose: Callable[[PoseEstimate, float], None] | None = None  # latency statistics
    on_failure: Callable[[str], None] | None = None


class FlightLoop:
    """One flight: the scheduling of :mod:`nanoflie.flight.loop` over its four parts."""

    def __init__(
        self,
        sc: Scenario,
        timeline: Timeline,
        clock: Clock,
        link: VehicleLink,
        truth: TruthFeed,
        source: FlightSource,
        controller: PositionController,
        observers: Iterable[FlightObserver],
        options: LoopOptions,
    ):
        self.sc, self.timeline, self.clock, self.link = sc, timeline, clock, link
        self.truth, self.source, self.controller = truth, source, controller
        self.observers, self.o = list(observers), options
        self.log = FlightLog()
        self.failsafe = PoseLossFailsafe(sc.controller, timeline.t_active)
        self.setpoint = ZERO
        self.next_sp = 0.0
        self.next_tel = 0.0
        self.sp_period = 1.0 / sc.controller.setpoint_hz
        self.t_land = 0.0
        if options.land_speed_m_s > 0.0:
            z_end = float(timeline.goal(options.t_end).p_BinW[2])
            self.t_land = max(0.0, z_end - options.land_z) / options.land_speed_m_s
        self.lo, self.hi = _room_bounds(sc)
        self.failure: str | None = None
        self.flight_time: float | None = None
        self.low_since: float | None = None
        self.overruns = 0
        self.vbat = float("nan")

    @property
    def t_stop(self) -> float:
        return self.o.t_end + self.t_land

    def run(self, progress: Callable[[float, float], None] | None = None) -> float:
        """Fly until the end, a failure or the battery; returns the flight time reached."""
        next_progress, t_end = 0.0, self.o.t_end
        t = self.clock.now()
        while t < self.t_stop - 1e-9:
            self._observe(t)
            self._poses(t)
            self._setpoint(t)
            self._telemetry(t)
            if self._truth_rows(t):
                break
            if progress is not None and t >= next_progress:
                progress(min(t, t_end), t_end)
                next_progress = t + 1.0
            self.clock.wait_until(self._next_event_t())
            t = self.clock.now()
        if progress is not None:
            progress(min(t, t_end), t_end)
        return t

    def result(
        self,
        seed: int,
        source,
        vehicle,
        duration_s: float,
        wall_s: float,
        diagnostics: dict,
        flight_time_s: float | None = None,
    ) -> FlightResult:
        """The flight's result: the log, the outcome and what the source and vehicle report."""
        scored = source.scored_estimates() if hasattr(source, "scored_estimates") else None
        return FlightResult(
            scenario=self.sc,
            seed=seed,
            log=self.log,
            timeline=self.timeline,
            stable=self.failure is None,
            failure=self.failure,
            duration_s=duration_s,
            wall_s=wall_s,
            flight_time_s=flight_time_s,
            estimator_name=source.name,
            vehicle=vehicle,
            source_diagnostics=diagnostics,
            pose_loss=self.failsafe.events,
            scored_estimates=scored,
        )

    # -- the tick kinds ----------------------------------------------------------------------
    def _observe(self, t: float) -> None:
        for obs in self.observers:
            if t >= obs.next_event_t() - 1e-9:
                obs.advance(t)

    def _goal(self, t: float):
        if t > self.o.t_end and self.t_land > 0.0:
            return self.timeline.landing_goal(t, self.o.t_end, self.o.land_speed_m_s, self.o.land_z)
        return self.timeline.goal(t)

    def _poses(self, t: float) -> None:
        for pose in self.source.advance(t):
            self.log.estimates.append(pose)
            for obs in self.observers:
                obs.on_pose(pose)
            if t < self.timeline.t_active or not pose.valid or not finite_pose(pose):
                continue
            if self.o.on_pose is not None:
                self.o.on_pose(pose, t)
            self.failsafe.pose(t)
            t_goal = pose.t_receive if pose.t_receive is not None else t
            self.setpoint = self.controller.update(pose, self._goal(t_goal))
            self._terms()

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

    def _setpoint(self, t: float) -> None:
        if t < self.next_sp - 1e-9:
            return
        self.next_sp += self.sp_period
        if self.next_sp < t:  # the wall-clock loop fell behind: resynchronise, do not burst
            self.overruns += 1
            self.next_sp = t + self.sp_period
        active = t >= self.timeline.t_active
        sp = self.setpoint if active else ZERO
        sp = Setpoint(t, sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
        if active:
            sp = self.failsafe.override(t, sp) or sp
        self.link.send(sp, t)
        for obs in self.observers:
            obs.on_setpoint(sp)

    def _telemetry(self, t: float) -> None:
        period = self.link.telemetry_period_s
        if period > 0.0:
            if t < self.next_tel - 1e-9:
                return
            self.next_tel += period
        msgs = self.link.telemetry(t)
        if not msgs:
            return
        for msg in msgs:
            if isinstance(msg, Battery):
                self.vbat = msg.vbat_v
        self.source.feed_telemetry(msgs)
        for obs in self.observers:
            for msg in msgs:
                obs.on_telemetry(msg)

    def _truth_rows(self, t: float) -> bool:
        """Log the ground truth that is due; True when the flight must stop."""
        rows = self.truth.rows(t)
        for row in rows:
            self._record(*row)
        if not rows:
            return False
        t_row, p, q = rows[-1]
        tl = self.timeline
        if t_row > tl.t_active + 0.5 and t_row <= self.o.t_end:
            failure = check_stability(
                p,
                q,
                self._goal(t_row),
                tl.previous_goal(t_row),
                self.lo,
                self.hi,
                self.sc.stability,
                t_row > tl.t_ramp_end,
            )
            if failure:
                self.failure = self._with_failsafe(failure, t)
                if self.o.on_failure is not None:
                    self.o.on_failure(self.failure)
                return True
        return self._battery_empty(t_row, p)

    def _record(self, t: float, p: np.ndarray, q: np.ndarray) -> None:
        log = self.log
        if log.t and t <= log.t[-1]:
            return  # out of order or repeated
        g = self._goal(t)
        thrust_frac, vbat, pwm = self.link.status()
        vbat = self.vbat if vbat is None else vbat
        log.t.append(t)
        log.p_gt.append(p)
        log.q_gt.append(q)
        log.p_ref.append(g.p_BinW)
        log.record.append("none" if t > self.o.t_end else self.timeline.record_kind(t))
        log.thrust_frac.append(thrust_frac)
        log.vbat.append(vbat)
        if self.observers:
            sample = {
                "p_gt": p,
                "q_gt": q,
                "p_ref": g.p_BinW,
                "thrust_frac": thrust_frac,
                "vbat": vbat,
                "pwm": pwm,
            }
            for obs in self.observers:
                obs.on_tick(t, sample)

    def _with_failsafe(self, failure: str, t: float) -> str:
        fs = self.failsafe
        if not fs.events or fs.since is None:
            return failure
        t_lost, _, kind = fs.events[-1]
        what = "landed blind" if kind == "landed" else "levelled, holding thrust"
        return (
            f"pose lost at {t_lost:.2f} s ({t - t_lost:.1f} s without a valid pose; "
            f"failsafe {what}): {failure}"
        )

    def _battery_empty(self, t: float, p: np.ndarray) -> bool:
        tl = self.timeline
        if not self.o.until_battery_empty or t <= tl.t_ramp_end + 5.0:
            return False
        if self._goal(t).p_BinW[2] - p[2] > 0.25:
            self.low_since = t if self.low_since is None else self.low_since
            if t - self.low_since > 2.0:
                self.flight_time = self.low_since - tl.t_active
                return True
        else:
            self.low_since = None
        return False

    def _next_event_t(self) -> float:
        t_next = min(
            self.source.next_event_t(), self.next_sp, self.truth.next_event_t(), self.t_stop
        )
        if self.link.telemetry_period_s > 0.0:
            t_next = min(t_next, self.next_tel)
        for obs in self.observers:
            t_next = min(t_next, obs.next_event_t())
        return t_next


def _room_bounds(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    from nanoflie.models.rooms import room_bounds

    return room_bounds(sc.world.room)
