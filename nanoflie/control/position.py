"""Position control as in the thesis (sec. 5.4, 6.7): four parallel controllers at the pose rate.

- x and y: PD on the error in the yaw-rotated frame, mapped linearly to pitch and roll;
- z: PID plus a constant hover-thrust offset, with a strong integral because the hover thrust
  drifts as the battery discharges;
- heading: the wrapped yaw error to a yaw rate.

The output follows cflib's ``send_setpoint`` convention: +pitch nose down (fly +x), +roll right
side down (fly -y), +yawrate clockwise. P, I and D contributions are published after each
update in :attr:`ThesisPositionController.terms`.
"""

from __future__ import annotations

import math

import numpy as np

from nanoflie.control.options import ThesisPidOptions
from nanoflie.core.geometry.rotation import yaw_from_quat
from nanoflie.core.messages import ControllerTerms, Goal, PoseEstimate, Setpoint
from nanoflie.firmware.pid import PidGains, PidState, pid_step, wrap_deg


class ThesisPositionController:
    """PD in x/y, PID plus offset in z, P on heading; call :meth:`update` per pose."""

    name = "thesis_pid"

    def __init__(self, options: ThesisPidOptions | None = None):
        self.options = options or ThesisPidOptions()
        self.reset()

    def reset(self) -> None:
        self._x, self._y, self._z = PidState(), PidState(), PidState()
        self._t_prev: float | None = None
        self._dfilt = [0.0, 0.0, 0.0]
        self.terms: ControllerTerms | None = None
        self._last = Setpoint(0.0, 0.0, 0.0, 0.0, 0)

    def _gains(self):
        o = self.options
        return (
            PidGains(o.kp_xy_deg_m, o.ki_xy_deg_ms, o.kd_xy_deg_s_m, o.i_limit_xy_m_s),
            PidGains(o.kp_z_pwm_m, o.ki_z_pwm_ms, o.kd_z_pwm_s_m, o.i_limit_z_m_s),
        )

    def update(self, pose: PoseEstimate, goal: Goal) -> Setpoint:
        o = self.options
        if (
            not pose.valid
            or not np.all(np.isfinite(pose.p_BinW))
            or not np.all(np.isfinite(pose.q_WtoB_wxyz))
        ):
            return self._last  # hold: never act on a NaN pose
        dt = 0.0 if self._t_prev is None else pose.t - self._t_prev
        if dt <= 0.0 or dt > o.max_dt_s:
            if self._t_prev is not None and dt <= 0.0:
                return self._last  # out-of-order or repeated pose
            # first pose or a long gap: prime the derivative without a kick
            dt = 1e-3
            fresh = True
        else:
            fresh = False
        self._t_prev = pose.t
        yaw = yaw_from_quat(pose.q_WtoB_wxyz)
        e = np.asarray(goal.p_BinW, dtype=float) - pose.p_BinW
        c, s = math.cos(yaw), math.sin(yaw)
        ex = c * e[0] + s * e[1]
        ey = -s * e[0] + c * e[1]
        ez = float(e[2])
        g_xy, g_z = self._gains()
        if fresh:
            for st, err in ((self._x, ex), (self._y, ey), (self._z, ez)):
                st.prev_error = err
        out_x = pid_step(self._x, 0.0, 0.0, dt, g_xy, "error", error=ex)
        out_y = pid_step(self._y, 0.0, 0.0, dt, g_xy, "error", error=ey)
        integ_before = self._z.integ
        out_z = pid_step(self._z, 0.0, 0.0, dt, g_z, "error", error=ez)
        if o.d_cutoff_hz > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * o.d_cutoff_hz * dt)
            for i, st in enumerate((self._x, self._y, self._z)):
                self._dfilt[i] += a * (st.out_d - self._dfilt[i])
            out_x += self._dfilt[0] - self._x.out_d
            out_y += self._dfilt[1] - self._y.out_d
            out_z += self._dfilt[2] - self._z.out_d
        lim = o.max_angle_deg
        pitch = max(-lim, min(lim, out_x))
        roll = max(-lim, min(lim, -out_y))
        if abs(out_z) > o.thrust_range_pwm and out_z * ez > 0.0:
            # anti-windup: no integration while the thrust sits on its threshold
            out_z -= self._z.out_i - g_z.ki * integ_before
            self._z.integ = integ_before
            self._z.out_i = g_z.ki * integ_before
        thrust = o.hover_thrust_pwm + max(-o.thrust_range_pwm, min(o.thrust_range_pwm, out_z))
        thrust = max(o.thrust_min_pwm, min(o.thrust_max_pwm, thrust))
        eyaw = wrap_deg(math.degrees(goal.yaw_rad - yaw))
        yawrate = max(-o.max_yawrate_deg_s, min(o.max_yawrate_deg_s, -o.kp_yaw_deg_s_deg * eyaw))
        self.terms = ControllerTerms(
            pose.t,
            p={"x": self._x.out_p, "y": self._y.out_p, "z": self._z.out_p},
            i={"x": self._x.out_i, "y": self._y.out_i, "z": self._z.out_i},
            d={"x": self._x.out_d, "y": self._y.out_d, "z": self._z.out_d},
        )
        self._last = Setpoint(pose.t, roll, pitch, yawrate, int(thrust))
        return self._last
