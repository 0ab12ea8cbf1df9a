"""The high-level commander's planner (``planner.c``): takeoff, land, go-to, spiral and
uploaded trajectories as one state machine over :mod:`.pptraj`.

Times ``t`` in seconds of firmware uptime (a C ``float``), positions in m, yaw in radians.
Takeoff, landing and go-to plan one degree-7 piece that starts from the given state and ends
at rest (zero velocity and acceleration, a linear go-to at the constant velocity instead),
turning the yaw the shorter way. A landing ends in ``IDLE`` at the first goal asked after
its end. Only uncompressed (``poly4d``) uploaded trajectories are supported here.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from nanoflie.firmware.cf2.filters import ONE, ZERO, F, cosf, sinf
from nanoflie.firmware.cf2.pptraj import (
    PiecewiseTraj,
    normalize_radians,
    pieces_from_memory,
    plan_7th_order_no_jerk,
    shortest_signed_angle_radians,
    traj_eval_invalid,
)
from nanoflie.firmware.cf2.types import TrajPoint, Vec3

_PI = F(3.14159265358979)  # arm_math.h PI
_TWO_PI = F(2) * _PI


class TrajectoryState(IntEnum):
    """``enum trajectory_state``."""

    IDLE = 0  # motors off
    FLYING = 1  # follow a trajectory, then hover at its end
    LANDING = 3  # follow a trajectory, cut the motors when it ends
    DISABLED = 4  # no setpoints, but no motors-off either (a low-level stream took over)


class TrajectoryType(IntEnum):
    PIECEWISE = 0
    PIECEWISE_COMPRESSED = 1


def _f32vec(v: Vec3) -> tuple[np.float32, np.float32, np.float32]:
    return F(v.x), F(v.y), F(v.z)


def _vec(x, y, z) -> Vec3:
    return Vec3(float(x), float(y), float(z))


class Planner:
    """``struct planner`` after ``plan_init``; the methods are the ``plan_*`` functions."""

    def __init__(self) -> None:
        self.state = TrajectoryState.IDLE
        self.type = TrajectoryType.PIECEWISE
        self.reversed = False
        self.trajectory: PiecewiseTraj | None = None
        self.planned_trajectory = PiecewiseTraj()

    def stop(self) -> None:
        self.state = TrajectoryState.IDLE

    def is_stopped(self) -> bool:
        return self.state == TrajectoryState.IDLE

    def disable(self) -> None:
        self.state = TrajectoryState.DISABLED

    def is_disabled(self) -> bool:
        return self.state == TrajectoryState.DISABLED

    def is_finished(self, t: float) -> bool:
        """``plan_is_finished`` (True with no trajectory yet)."""
        if self.trajectory is None:
            return True
        return self.trajectory.is_finished(t)

    def current_goal(self, t: float) -> TrajPoint:
        """``plan_current_goal``: the goal while flying or landing, else an invalid one."""
        if self.state == TrajectoryState.LANDING and self.is_finished(t):
            self.state = TrajectoryState.IDLE
            return self._eval(t)  # the C falls through to one last evaluation
        if self.state in (TrajectoryState.LANDING, TrajectoryState.FLYING):
            return self._eval(t)
        return traj_eval_invalid()

    def _eval(self, t: float) -> TrajPoint:
        if self.trajectory is None:
            return traj_eval_invalid()
        if self.reversed:
            return self.trajectory.eval_reversed(t)
        return self.trajectory.eval(t)

    def _start_planned(self, state: TrajectoryState, t: float) -> int:
        self.reversed = False
        self.state = state
        self.type = TrajectoryType.PIECEWISE
        self.planned_trajectory.t_begin = F(t)
        self.trajectory = self.planned_trajectory
        return 0

    def _takeoff_or_landing(
        self,
        curr_pos: Vec3,
        curr_yaw: float,
        hover_height: float,
        hover_yaw: float,
        duration: float,
    ) -> None:
        hover_pos = Vec3(curr_pos.x, curr_pos.y, float(F(hover_height)))
        hover_yaw_n = normalize_radians(F(hover_yaw))
        curr_yaw_n = normalize_radians(F(curr_yaw))
        goal_yaw = curr_yaw_n + shortest_signed_angle_radians(curr_yaw_n, hover_yaw_n)
        plan_7th_order_no_jerk(
            self.planned_trajectory,
            duration,
            curr_pos,
            curr_yaw_n,
            Vec3(),
            ZERO,
            Vec3(),
            hover_pos,
            goal_yaw,
            Vec3(),
            ZERO,
            Vec3(),
        )

    def takeoff(
        self,
        curr_pos: Vec3,
        curr_yaw: float,
        hover_height: float,
        hover_yaw: float,
        duration: float,
        t: float,
    ) -> int:
        """``plan_takeoff``: 1 unless idle."""
        if self.state != TrajectoryState.IDLE:
            return 1
        self._takeoff_or_landing(curr_pos, curr_yaw, hover_height, hover_yaw, duration)
        return self._start_planned(TrajectoryState.FLYING, t)

    def land(
        self,
        curr_pos: Vec3,
        curr_yaw: float,
        hover_height: float,
        hover_yaw: float,
        duration: float,
        t: float,
    ) -> int:
        """``plan_land``: 1 if already landing."""
        if self.state == TrajectoryState.LANDING:
            return 1
        self._takeoff_or_landing(curr_pos, curr_yaw, hover_height, hover_yaw, duration)
        return self._start_planned(TrajectoryState.LANDING, t)

    def go_to_from(
        self,
        curr_eval: TrajPoint,
        relative: bool,
        linear: bool,
        hover_pos: Vec3,
        hover_yaw: float,
        duration: float,
        t: float,
    ) -> int:
        """``plan_go_to_from``: to ``hover_pos`` (relative: to the current goal plus it)."""
        hx, hy, hz = _f32vec(hover_pos)
        cx, cy, cz = _f32vec(curr_eval.pos)
        yaw = F(hover_yaw)
        if relative:
            hx, hy, hz = hx + cx, hy + cy, hz + cz
            yaw = yaw + F(curr_eval.yaw)
        curr_yaw = normalize_radians(F(curr_eval.yaw))
        yaw = normalize_radians(yaw)
        delta_yaw = shortest_signed_angle_radians(curr_yaw, yaw)
        goal_yaw = curr_yaw + delta_yaw
        goal = _vec(hx, hy, hz)
        start = _vec(cx, cy, cz)
        d = F(duration)
        if linear:
            inv = ONE / d  # vdiv
            vel = _vec((hx - cx) * inv, (hy - cy) * inv, (hz - cz) * inv)
            omz = delta_yaw / d
            plan_7th_order_no_jerk(
                self.planned_trajectory,
                d,
                start,
                curr_yaw,
                vel,
                omz,
                Vec3(),
                goal,
                goal_yaw,
                vel,
                omz,
                Vec3(),
            )
        else:
            plan_7th_order_no_jerk(
                self.planned_trajectory,
                d,
                start,
                curr_yaw,
                curr_eval.vel,
                F(curr_eval.omega.z),
                curr_eval.acc,
                goal,
                goal_yaw,
                Vec3(),
                ZERO,
                Vec3(),
            )
        return self._start_planned(TrajectoryState.FLYING, t)

    def go_to(
        self,
        relative: bool,
        linear: bool,
        hover_pos: Vec3,
        hover_yaw: float,
        duration: float,
        t: float,
    ) -> int:
        """``plan_go_to``: from the current goal at ``t``."""
        setpoint = self.current_goal(t)
        return self.go_to_from(setpoint, relative, linear, hover_pos, hover_yaw, duration, t)

    def start_trajectory(
        self,
        trajectory: PiecewiseTraj,
        reversed: bool,
        relative_position: bool,
        relative_yaw: bool,
        start_from: Vec3,
        start_yaw: float,
    ) -> int:
        """``plan_start_trajectory``. The caller sets ``t_begin`` and ``timescale`` first, as
        the HL commander does; a relative start shifts the trajectory (and, with
        ``relative_yaw``, turns it) so that it begins at ``start_from``."""
        self.reversed = bool(reversed)
        self.state = TrajectoryState.FLYING
        self.type = TrajectoryType.PIECEWISE
        self.trajectory = trajectory
        trajectory.shift = Vec3()
        trajectory.shift_yaw = ZERO
        if relative_position:
            if reversed:
                init = trajectory.eval_reversed(trajectory.t_begin)
            else:
                init = trajectory.eval(trajectory.t_begin)
            sx, sy, sz = _f32vec(start_from)
            px, py, pz = _f32vec(init.pos)
            trajectory.shift = _vec(sx - px, sy - py, sz - pz)
            if relative_yaw:
                traj_yaw = normalize_radians(F(init.yaw))
                start = normalize_radians(F(start_yaw))
                trajectory.shift_yaw = shortest_signed_angle_radians(traj_yaw, start)
        return 0

    def spiral_from(
        self,
        curr_eval: TrajPoint,
        sideways: bool,
        clockwise: bool,
        spiral_angle: float,
        radius0: float,
        radius_f: float,
        ascent: float,
        duration: float,
        t: float,
    ) -> int:
        """``plan_spiral_from``: a spiral arc of ``spiral_angle`` (clamped to +-2 pi) from
        ``radius0`` to ``radius_f`` while climbing ``ascent``, yaw following the arc."""
        angle = min(max(F(spiral_angle), -_TWO_PI), _TWO_PI)
        r0, rf = max(F(radius0), ZERO), max(F(radius_f), ZERO)
        sense = F(-1 + 2 * int(bool(clockwise)))
        d, up = F(duration), F(ascent)
        omz = -sense * angle / d
        dz, dr = up / d, (rf - r0) / d
        phi0 = normalize_radians(F(curr_eval.yaw))
        phi_f = phi0 - sense * angle
        c0, s0, cf, sf = cosf(phi0), sinf(phi0), cosf(phi_f), sinf(phi_f)
        pos0, vel0, acc0, pos_f, vel_f, acc_f = _spiral_boundary(
            _f32vec(curr_eval.pos), bool(sideways), sense, r0, rf, c0, s0, cf, sf, omz, dr, dz, up
        )
        plan_7th_order_no_jerk(
            self.planned_trajectory, d, pos0, phi0, vel0, omz, acc0, pos_f, phi_f, vel_f, omz, acc_f
        )
        return self._start_planned(TrajectoryState.FLYING, t)


def _spiral_boundary(pos0, sideways: bool, sense, r0, rf, c0, s0, cf, sf, omz, dr, dz, up):
    """The spiral's start and end states, term by term as ``plan_spiral_from`` writes them."""
    x0, y0, z0 = pos0
    two = F(2)
    if sideways:
        x_c, y_c = x0 + sense * r0 * c0, y0 + sense * r0 * s0
        dx0 = sense * (r0 * s0 * omz - dr * c0)
        ddx0 = sense * (r0 * c0 * omz * omz + two * dr * s0 * omz)
        x_f = -sense * rf * cf
        dx_f = sense * (rf * sf * omz - dr * cf)
        ddx_f = sense * (rf * cf * omz * omz + two * dr * sf * omz)
        dy0 = sense * (-r0 * c0 * omz - dr * s0)
        ddy0 = sense * (r0 * s0 * omz * omz - two * dr * c0 * omz)
        y_f = -sense * rf * sf
        dy_f = sense * (-rf * cf * omz - dr * sf)
        ddy_f = sense * (rf * sf * omz * omz - two * dr * cf * omz)
    else:
        x_c, y_c = x0 + sense * r0 * s0, y0 - sense * r0 * c0
        dx0 = -sense * (r0 * c0 * omz + dr * s0)
        ddx0 = sense * (r0 * s0 * omz * omz - two * dr * c0 * omz)
        x_f = -sense * rf * sf
        dx_f = -sense * (rf * cf * omz + dr * sf)
        ddx_f = sense * (rf * sf * omz * omz - two * dr * cf * omz)
        dy0 = sense * (-r0 * s0 * omz + dr * c0)
        ddy0 = sense * (-r0 * c0 * omz * omz - two * dr * s0 * omz)
        y_f = sense * rf * cf
        dy_f = sense * (-rf * sf * omz + dr * cf)
        ddy_f = sense * (-rf * cf * omz * omz - two * dr * sf * omz)
    return (
        _vec(x0, y0, z0),
        _vec(dx0, dy0, dz),
        _vec(ddx0, ddy0, ZERO),
        _vec(x_c + x_f, y_c + y_f, z0 + up),
        _vec(dx_f, dy_f, dz),
        _vec(ddx_f, ddy_f, ZERO),
    )


def trajectory_from_memory(
    memory: bytes, offset: int, n_pieces: int, t_begin: float, timescale: float
) -> PiecewiseTraj:
    """An uploaded poly4d trajectory as the HL commander prepares it before starting it."""
    return PiecewiseTraj(pieces_from_memory(memory, offset, n_pieces), F(t_begin), F(timescale))
