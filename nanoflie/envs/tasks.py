"""Tasks: the goal, the reward, the crash test and the start point of an episode.

A task knows nothing about stepping or time keeping (the env owns those); it is told the time
and the true state after each step. All three share :func:`shaped_reward` and
:func:`crash_reason`; they differ in their goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.envs.options import CrashOptions, EnvOptions, RewardOptions


@dataclass(frozen=True, slots=True)
class GoalState:
    p_BinW: tuple[float, float, float]
    v_BinW: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0


def tilt_deg(q_wxyz: list[float]) -> float:
    """Angle between the body z axis and world up."""
    _, x, y, _ = q_wxyz
    up_z = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, up_z))))


def crash_reason(
    p: list[float], q: list[float], ncon: int, lo: np.ndarray, hi: np.ndarray, opts: CrashOptions
) -> str | None:
    """Why the episode must end as a crash, or None (``lo``, ``hi``: the room, lists or arrays)."""
    if not math.isfinite(p[0] + p[1] + p[2] + q[0] + q[1] + q[2] + q[3]):
        return "diverged: non-finite state"
    x, y, z = p[0], p[1], p[2]
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
        for i, axis in enumerate("xyz"):
            if p[i] < lo[i] or p[i] > hi[i]:
                return f"left the room in {axis} at ({x:.2f}, {y:.2f}, {z:.2f}) m"
    up_z = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])  # body z . world z = cos(tilt)
    if up_z < math.cos(math.radians(opts.max_tilt_deg)):
        return f"crashed: tilted {tilt_deg(q):.0f} deg"
    if p[2] < opts.floor_z_m:
        return "crashed: hit the floor"
    if opts.contact and ncon > 0:
        return "crashed: contact"
    return None


def shaped_reward(
    p: list[float], v: list[float], omega: list[float], goal: GoalState, action: list[float],
    r: RewardOptions,
) -> float:
    """alive - pos |e_p| - vel |e_v| - rate |omega| - action |a|^2 (see RewardOptions)."""
    gp, gv = goal.p_BinW, goal.v_BinW
    ex, ey, ez = p[0] - gp[0], p[1] - gp[1], p[2] - gp[2]
    vx, vy, vz = v[0] - gv[0], v[1] - gv[1], v[2] - gv[2]
    wx, wy, wz = omega
    a2 = action[0] ** 2 + action[1] ** 2 + action[2] ** 2 + action[3] ** 2
    return (
        r.alive
        - r.pos_weight * math.sqrt(ex * ex + ey * ey + ez * ez)
        - r.vel_weight * math.sqrt(vx * vx + vy * vy + vz * vz)
        - r.rate_weight * math.sqrt(wx * wx + wy * wy + wz * wz)
        - r.action_weight * a2
    )


class Task:
    """The base task; subclasses override :meth:`reset`, :meth:`goal` and :meth:`update`."""

    def __init__(self, options: EnvOptions):
        self.options = options
        self.reward_options = options.reward
        self.crash_options = options.crash

    def reset(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], float]:
        """Draw the episode's goals; return the centre of the start box and the heading."""
        raise NotImplementedError

    def goal(self, t: float) -> GoalState:
        raise NotImplementedError

    def update(self, t: float, p: list[float], dt: float) -> float:
        """Advance the task's own state after a step; returns a bonus added to the reward."""
        return 0.0

    def info(self) -> dict:
        return {}


class HoverTask(Task):
    def __init__(self, options: EnvOptions):
        super().__init__(options)
        h = options.hover
        p = (float(h.goal[0]), float(h.goal[1]), float(h.goal[2]))
        self._goal = GoalState(p, yaw_rad=math.radians(h.goal_yaw_deg))

    def reset(self, rng):
        return self._goal.p_BinW, self._goal.yaw_rad

    def goal(self, t):
        return self._goal


class WaypointsTask(Task):
    """A circuit of waypoints: the goal moves on after ``dwell_s`` inside ``reach_radius_m``."""

    def __init__(self, options: EnvOptions):
        super().__init__(options)
        self.wp_options = options.waypoints
        if not self.wp_options.waypoints and self.wp_options.random_count == 0:
            raise ValueError("waypoints: give at least one waypoint or set random_count > 0")
        self.waypoints: list[GoalState] = []
        self.index = 0
        self.reached = 0
        self._inside_s = 0.0

    def reset(self, rng):
        o = self.wp_options
        if o.random_count > 0:
            pts = rng.uniform(o.sample_lo, o.sample_hi, size=(o.random_count, 3)).tolist()
        else:
            pts = [list(w) for w in o.waypoints]
        self.waypoints = [GoalState((p[0], p[1], p[2])) for p in pts]
        self.index = 0
        self.reached = 0
        self._inside_s = 0.0
        return self.waypoints[0].p_BinW, 0.0

    def goal(self, t):
        return self.waypoints[self.index]

    def update(self, t, p, dt):
        g = self.waypoints[self.index].p_BinW
        e = math.sqrt((p[0] - g[0]) ** 2 + (p[1] - g[1]) ** 2 + (p[2] - g[2]) ** 2)
        o = self.wp_options
        if e > o.reach_radius_m:
            self._inside_s = 0.0
            return 0.0
        self._inside_s += dt
        if self._inside_s + 1e-9 < o.dwell_s:
            return 0.0
        self._inside_s = 0.0
        last = self.index == len(self.waypoints) - 1
        if last and not o.loop:
            return 0.0
        self.reached += 1
        self.index = 0 if last else self.index + 1
        return self.reward_options.reach_bonus

    def info(self):
        return {"waypoint_index": self.index, "waypoints_reached": self.reached}


class TrajectoryTask(Task):
    """Track a figure eight; the goal carries the reference velocity."""

    def __init__(self, options: EnvOptions):
        super().__init__(options)
        self.traj = options.trajectory
        self.phase = 0.0

    def reset(self, rng):
        self.phase = float(rng.uniform(0.0, 2.0 * math.pi)) if self.traj.random_phase else 0.0
        return self.goal(0.0).p_BinW, 0.0

    def goal(self, t):
        o = self.traj
        w = 2.0 * math.pi / o.period_s
        s = w * t + self.phase
        c = o.centre
        p = (c[0] + o.amplitude_x_m * math.sin(s), c[1] + o.amplitude_y_m * math.sin(2.0 * s), c[2])
        v = (o.amplitude_x_m * w * math.cos(s), 2.0 * o.amplitude_y_m * w * math.cos(2.0 * s), 0.0)
        return GoalState(p, v, 0.0)
