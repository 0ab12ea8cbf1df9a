"""The flight loop: wires a vehicle, a pose source and a position controller on the sim clock.

Events run in time order on the simulated clock: pose samples and their (lagged) arrivals,
the controller update on each arriving pose, the setpoint stream at ``setpoint_hz``, telemetry
draining and the ground-truth log at 100 Hz. The run is deterministic for a given scenario
and seed: every random stream is spawned from the seed in a fixed order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from nanoflie.control.position import ThesisPositionController
from nanoflie.control.predictive import PredictivePositionController
from nanoflie.errors import ScenarioError
from nanoflie.messages import Goal, PoseEstimate, Setpoint
from nanoflie.rng import RandomStreams
from nanoflie.scenario import Scenario
from nanoflie.sim.crazyflie import SimCrazyflie
from nanoflie.sim.world import World
from nanoflie.sources import FlightContext, FlightObserver, source_factory

LOG_DT = 0.01
BARE_CF1_MASS_KG = 0.01846  # thesis Table 7.1: the Crazyflie without the camera payload


def spawn_rngs(seed: int) -> RandomStreams:
    return RandomStreams.spawn(seed)


@dataclass
class Timeline:
    """The goal as a function of time, and the windows to score."""

    t_active: float  # controller starts
    t_ramp_end: float
    start_p: np.ndarray
    takeoff_p: np.ndarray
    segments: list[tuple[float, float, np.ndarray, float, str]]  # t0, t1, goal, yaw, record
    t_end: float

    @classmethod
    def from_scenario(cls, sc: Scenario, start_p: np.ndarray) -> Timeline:
        to = sc.mission.takeoff
        t_active = to.wait_calibration_s
        t_ramp_end = t_active + to.ramp_s
        takeoff_p = np.array([start_p[0], start_p[1], to.height_m])
        segs = [(t_active, t_ramp_end + to.settle_s, takeoff_p, 0.0, "none")]
        t = t_ramp_end + to.settle_s
        for s in sc.mission.segments:
            segs.append(
                (
                    t,
                    t + s.duration_s,
                    np.array(s.goal, dtype=float),
                    math.radians(s.yaw_deg),
                    s.record,
                )
            )
            t += s.duration_s
        return cls(t_active, t_ramp_end, np.asarray(start_p, float), takeoff_p, segs, t)

    def goal(self, t: float) -> Goal:
        if t < self.t_ramp_end:
            a = (
                0.0
                if self.t_ramp_end <= self.t_active
                else (t - self.t_active) / (self.t_ramp_end - self.t_active)
            )
            a = min(1.0, max(0.0, a))
            z = self.start_p[2] + a * (self.takeoff_p[2] - self.start_p[2])
            return Goal(np.array([self.takeoff_p[0], self.takeoff_p[1], z]))
        for _t0, t1, g, yaw, _ in self.segments:
            if t < t1:
                return Goal(g, yaw)
        t0, t1, g, yaw, _ = self.segments[-1]
        return Goal(g, yaw)

    def previous_goal(self, t: float) -> np.ndarray:
        """The goal before the one active at ``t`` (the start of the current step)."""
        prev = self.takeoff_p
        for _t0, t1, g, _, _ in self.segments:
            if t < t1:
                return prev
            prev = g
        return prev

    def record_kind(self, t: float) -> str:
        for t0, t1, _, _, rec in self.segments:
            if t0 <= t < t1:
                return rec
        return "none"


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
    vehicle: SimCrazyflie
    source_diagnostics: dict = field(default_factory=dict)
    # Pose-loss failsafe episodes: (t_lost, t_back or None, "held" | "landed").
    pose_loss: list[tuple[float, float | None, str]] = field(default_factory=list)
    # The source's own estimator poses when it scores one apart from the poses it hands the
    # controller (the VI-SLAM, run open loop or bootstrapped on mocap); None otherwise.
    scored_estimates: list[PoseEstimate] | None = None

    @property
    def realtime_factor(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")


def make_controller(sc: Scenario):
    c = sc.controller
    if c.kind == "predictive":
        return PredictivePositionController(c.predictive)
    return ThesisPositionController(c.thesis_pid)


def build_world(sc: Scenario, factory=None) -> World:
    """Compile the scenario's world, letting the pose source add what it needs first."""
    from nanoflie import models

    w = sc.world
    root = models.build_world(
        sc.vehicle.model,
        w.room,
        start_pos=w.start_p,
        start_yaw_rad=math.radians(w.start_yaw_deg),
        timestep=w.physics_dt,
    )
    prepare = getattr(factory, "prepare_mjcf", None)
    if prepare is not None:
        prepare(sc, root)
    mo = sc.vehicle.motors
    world = World(
        sc.vehicle.model,
        w,
        mjcf_root=root,
        motor_time_constant_s=mo.time_constant_s if mo.lag else None,
    )
    if not sc.vehicle.payload:
        if sc.vehicle.model != "crazyflie1_camera":
            raise ScenarioError(
                "payload: false applies to crazyflie1_camera only", key="vehicle.payload"
            )
        world.set_vehicle_mass(BARE_CF1_MASS_KG)
    return world


class PoseLossFailsafe:
    """What the host does when valid poses stop arriving in flight.

    The last controller output would keep the vehicle tilted in whatever direction it last
    corrected, so after ``pose_timeout_s`` without a valid pose the host commands level
    attitude and no yaw rate at the thrust it sent on average over the last second (about the
    hover thrust, which the z loop's integral tracks). That lasts ``failsafe_hold_s``, long
    enough for a tracker to reacquire or the VI-SLAM to relocalise; after that the thrust
    falls by ``failsafe_descent_pwm_s`` per second: a blind landing (from 1 m it touches down
    at about 1 m/s). A valid pose hands control back, also while landing.
    """

    def __init__(self, options, t_active: float):
        self.options = options
        self.last_pose_t = t_active
        self.since: float | None = None
        self.thrust0 = 0.0
        self._thrust_avg: float | None = None
        self._t_prev = t_active
        self.events: list[tuple[float, float | None, str]] = []

    def pose(self, t: float) -> None:
        """A valid pose reached the controller at ``t``."""
        if self.since is not None:
            t0, _, kind = self.events[-1]
            self.events[-1] = (t0, t, kind)
            self.since = None
        self.last_pose_t = t

    def override(self, t: float, setpoint: Setpoint) -> Setpoint | None:
        """The setpoint to send instead of ``setpoint``, or None while poses are fresh."""
        o = self.options
        if self.since is None:
            if t - self.last_pose_t <= o.pose_timeout_s:
                # A 1 s running mean of the thrust sent, for the hold.
                a = min(1.0, max(0.0, t - self._t_prev))
                self._t_prev = t
                thrust = float(setpoint.thrust)
                avg = self._thrust_avg
                self._thrust_avg = thrust if avg is None else avg + a * (thrust - avg)
                return None
            self.since = t
            self.thrust0 = self._thrust_avg or float(setpoint.thrust)
            self.events.append((self.last_pose_t, None, "held"))
        held = t - self.since
        thrust = self.thrust0
        if held > o.failsafe_hold_s:
            if self.events[-1][2] != "landed":
                self.events[-1] = (self.events[-1][0], None, "landed")
            thrust -= o.failsafe_descent_pwm_s * (held - o.failsafe_hold_s)
        return Setpoint(t, 0.0, 0.0, 0.0, max(0, int(thrust)))


def fly(
    sc: Scenario,
    seed: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    observers: list[FlightObserver] | tuple[FlightObserver, ...] = (),
) -> FlightResult:
    """Fly ``sc`` in simulation and return the log (no files written).

    ``observers`` watch the flight (and may render sensors on their own schedule); they are
    told about every log tick, telemetry message, pose, setpoint and controller step.
    """
    seed = sc.seed if seed is None else seed
    rngs = spawn_rngs(seed)
    factory = source_factory(sc.pose_source.kind)
    world = build_world(sc, factory)
    vehicle = SimCrazyflie(world, sc.vehicle, rngs)
    timeline = Timeline.from_scenario(sc, np.array(sc.world.start_p, dtype=float))
    t_end = timeline.t_end if duration_s is None else min(duration_s, timeline.t_end)
    if sc.mission.until_battery_empty:
        t_end = duration_s if duration_s is not None else 900.0
    controller = make_controller(sc)
    qa = vehicle._qadr
    qpos = vehicle.data.qpos

    def truth():
        return vehicle.t, qpos[qa : qa + 3].copy(), qpos[qa + 3 : qa + 7].copy()

    observers = list(observers)
    ctx = FlightContext(sc, world, vehicle, rngs, truth, observers)
    source = factory(ctx)
    for obs in observers:
        obs.start(ctx)
    log = FlightLog()
    sp_period = 1.0 / sc.controller.setpoint_hz
    next_sp = 0.0
    next_log = 0.0
    setpoint = Setpoint(0.0, 0.0, 0.0, 0.0, 0)
    failure = None
    flight_time = None
    low_since = None
    wall0 = time.perf_counter()
    next_progress = 0.0
    stab = sc.stability
    lo, hi = world.bounds_lo, world.bounds_hi
    dt = vehicle.dt
    result = None
    failsafe = PoseLossFailsafe(sc.controller, timeline.t_active)
    try:
        while vehicle.t < t_end - 1e-9:
            t = vehicle.t
            for obs in observers:
                if t >= obs.next_event_t() - 1e-9:
                    obs.advance(t)
            for pose in source.advance(t):
                log.estimates.append(pose)
                for obs in observers:
                    obs.on_pose(pose)
                if t >= timeline.t_active and pose.valid and _finite_pose(pose):
                    failsafe.pose(t)
                    setpoint = controller.update(pose, timeline.goal(pose.t_receive or t))
                    terms = getattr(controller, "terms", None)
                    if terms is not None:
                        log.terms_t.append(terms.t)
                        for kind in ("p", "i", "d"):
                            for axis, v in getattr(terms, kind).items():
                                log.terms.setdefault(axis, {}).setdefault(kind, []).append(v)
                        for obs in observers:
                            obs.on_terms(terms)
            if t >= next_sp - 1e-9:
                next_sp += sp_period
                sp = setpoint if t >= timeline.t_active else Setpoint(t, 0.0, 0.0, 0.0, 0)
                sp = Setpoint(t, sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
                if t >= timeline.t_active:
                    sp = failsafe.override(t, sp) or sp
                vehicle.send_setpoint(sp)
                for obs in observers:
                    obs.on_setpoint(sp)
            if t >= next_log - 1e-9:
                next_log += LOG_DT
                msgs = list(vehicle.telemetry())
                if msgs:
                    source.feed_telemetry(msgs)
                    for obs in observers:
                        for msg in msgs:
                            obs.on_telemetry(msg)
                _, p, q = truth()
                g = timeline.goal(t)
                log.t.append(t)
                log.p_gt.append(p)
                log.q_gt.append(q)
                log.p_ref.append(g.p_BinW)
                log.record.append(timeline.record_kind(t))
                log.thrust_frac.append(vehicle.thrust_fraction)
                log.vbat.append(vehicle.battery.vbat)
                if observers:
                    sample = {
                        "p_gt": p,
                        "q_gt": q,
                        "p_ref": g.p_BinW,
                        "thrust_frac": vehicle.thrust_fraction,
                        "vbat": vehicle.battery.vbat,
                        "pwm": vehicle.pwm,
                    }
                    for obs in observers:
                        obs.on_tick(t, sample)
                if t > timeline.t_active + 0.5:
                    failure = _check(
                        p, q, g, timeline.previous_goal(t), lo, hi, stab, t > timeline.t_ramp_end
                    )
                    if failure and failsafe.events and failsafe.since is not None:
                        t_lost, _, kind = failsafe.events[-1]
                        what = "landed blind" if kind == "landed" else "levelled, holding thrust"
                        failure = (
                            f"pose lost at {t_lost:.2f} s ({t - t_lost:.1f} s without a valid "
                            f"pose; failsafe {what}): {failure}"
                        )
                    if failure:
                        break
                if sc.mission.until_battery_empty and t > timeline.t_ramp_end + 5.0:
                    if g.p_BinW[2] - p[2] > 0.25:
                        low_since = t if low_since is None else low_since
                        if t - low_since > 2.0:
                            flight_time = low_since - timeline.t_active
                            break
                    else:
                        low_since = None
                if progress is not None and t >= next_progress:
                    progress(t, t_end)
                    next_progress = t + 1.0
            t_next = min(source.next_event_t(), next_sp, next_log, t_end)
            for obs in observers:
                t_next = min(t_next, obs.next_event_t())
            steps = max(1, int(math.ceil((t_next - t) / dt - 1e-6)))
            vehicle.step_until(t + steps * dt)
        wall = time.perf_counter() - wall0
        if progress is not None:
            progress(vehicle.t, t_end)
        result = FlightResult(
            scenario=sc,
            seed=seed,
            log=log,
            timeline=timeline,
            stable=failure is None,
            failure=failure,
            duration_s=vehicle.t,
            wall_s=wall,
            flight_time_s=flight_time,
            estimator_name=source.name,
            vehicle=vehicle,
            source_diagnostics=source.diagnostics(),
            pose_loss=failsafe.events,
            scored_estimates=(
                source.scored_estimates() if hasattr(source, "scored_estimates") else None
            ),
        )
    finally:
        source.close()
        for obs in observers:
            obs.finish(result)
    return result


def _finite_pose(pose: PoseEstimate) -> bool:
    return bool(np.all(np.isfinite(pose.p_BinW)) and np.all(np.isfinite(pose.q_WtoB_wxyz)))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    n2 = float(ab @ ab)
    u = 0.0 if n2 == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / n2))
    return float(np.linalg.norm(p - (a + u * ab)))


def _check(p, q, goal: Goal, prev_goal: np.ndarray, lo, hi, stab, airborne: bool) -> str | None:
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return "diverged: non-finite state"
    if np.any(p < lo) or np.any(p > hi):
        return f"left the room at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m"
    err = _segment_distance(p, prev_goal, goal.p_BinW)
    if err > stab.max_error_m:
        return f"diverged: {err:.2f} m from the path to the goal"
    w, x, y, z = q
    up_z = 1.0 - 2.0 * (x * x + y * y)  # body z axis . world z
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
    if tilt > stab.max_tilt_deg:
        return f"crashed: tilted {tilt:.0f} deg"
    if airborne and p[2] < 0.03 and goal.p_BinW[2] > 0.2:
        return "crashed: hit the floor"
    return None
