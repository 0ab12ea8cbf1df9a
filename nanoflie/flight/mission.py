"""The mission on a clock: the goal over time, what counts as a failed flight, the failsafe.

Shared by every flight loop (:mod:`nanoflie.flight.loop`), simulated or on hardware:

* :class:`Timeline` turns the scenario's takeoff and segments into the goal at time ``t``,
  the previous goal (the start of the current step) and the scoring window of each instant;
* :func:`check_stability` names the first way a flight has failed (non-finite state, out of
  the room, off the path, tilted, on the floor), or returns None;
* :class:`PoseLossFailsafe` is what the host does when valid poses stop arriving in flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.core.messages import Goal, PoseEstimate, Setpoint
from nanoflie.scenario import Scenario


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

    def landing_goal(self, t: float, t_end: float, speed_m_s: float, z_floor: float) -> Goal:
        """After the mission (``t > t_end``): the last goal, descending at ``speed_m_s``."""
        goal = self.goal(t_end)
        z = max(z_floor, float(goal.p_BinW[2]) - speed_m_s * (t - t_end))
        return Goal(np.array([goal.p_BinW[0], goal.p_BinW[1], z]), goal.yaw_rad)

    def record_kind(self, t: float) -> str:
        for t0, t1, _, _, rec in self.segments:
            if t0 <= t < t1:
                return rec
        return "none"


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


def finite_pose(pose: PoseEstimate) -> bool:
    return bool(np.all(np.isfinite(pose.p_BinW)) and np.all(np.isfinite(pose.q_WtoB_wxyz)))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    n2 = float(ab @ ab)
    u = 0.0 if n2 == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / n2))
    return float(np.linalg.norm(p - (a + u * ab)))


def check_stability(
    p, q, goal: Goal, prev_goal: np.ndarray, lo, hi, stab, airborne: bool
) -> str | None:
    """The first way the flight at ``p``, ``q`` has failed, or None while it is fine."""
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
