"""A lag-compensating position controller: a delayed-measurement Kalman filter, a forward
predictor over the known pose lag, and LQR state feedback.

Why this one (the thesis's future work asks for "better motion control"): the thesis PD loop
acts on a pose that is 55-100 ms old, and differentiates a noisy position at 25 Hz. Both costs
are known and modelled here:

- each axis (world x, y, z) is a double integrator whose acceleration follows the command
  with a first-order lag ``tau_s`` (attitude loop plus motors), plus a constant unknown
  acceleration bias (hover-thrust error, trim, steady wind) that gives integral action;
- the Kalman filter runs at the *measurement* time of each pose, replaying the accelerations
  that were commanded in between, so a lagged pose updates the right state;
- the state is then predicted forward to the moment the new command takes effect
  (arrival time plus the radio's latency), using the commands already sent;
- an LQR gain on (position, velocity, acceleration) closes the loop on the predicted state.

Commands map to the commander as pitch = atan(a_x / g), roll = -atan(a_y / g) in the yaw frame,
and thrust = hover + k (a_z - bias).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import scipy.linalg

from nanoflie.control.options import PredictiveOptions
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.messages import ControllerTerms, Goal, PoseEstimate, Setpoint
from nanoflie.firmware.pid import wrap_deg


def lqr_gain(tau: float, q: tuple[float, float, float], r: float) -> np.ndarray:
    """Continuous-time LQR gain for x = (p, v, a), a' = (u - a) / tau."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau]])
    B = np.array([[0.0], [0.0], [1.0 / tau]])
    P = scipy.linalg.solve_continuous_are(A, B, np.diag(q), np.array([[r]]))
    return (B.T @ P / r).ravel()


def _model(tau: float) -> tuple[np.ndarray, np.ndarray]:
    # state (p, v, a, b): p' = v, v' = a + b, a' = (u - a)/tau, b' = 0
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 2] = 1.0
    A[1, 3] = 1.0
    A[2, 2] = -1.0 / tau
    B = np.array([0.0, 0.0, 1.0 / tau, 0.0])
    return A, B


class _Discretiser:
    def __init__(self, tau: float):
        self.A, self.B = _model(tau)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = int(round(dt * 1e5))
        hit = self._cache.get(key)
        if hit is None:
            M = np.zeros((5, 5))
            M[:4, :4] = self.A
            M[:4, 4] = self.B
            E = scipy.linalg.expm(M * (key * 1e-5))
            hit = (E[:4, :4], E[:4, 4])
            if len(self._cache) < 4096:
                self._cache[key] = hit
        return hit


class PredictivePositionController:
    name = "predictive"

    def __init__(self, options: PredictiveOptions | None = None):
        self.options = o = options or PredictiveOptions()
        self.k_xy = lqr_gain(o.tau_s, (o.q_pos, o.q_vel, o.q_acc), o.r_acc)
        self.k_z = lqr_gain(o.tau_s, (o.q_pos_z, o.q_vel, o.q_acc), o.r_acc_z)
        self._disc = _Discretiser(o.tau_s)
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros((3, 4))  # per world axis: p, v, a, b
        self.P = np.tile(np.diag([1.0, 1.0, 1.0, 1.0]), (3, 1, 1))
        self._t_filter: float | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=400)
        self._last = Setpoint(0.0, 0.0, 0.0, 0.0, 0)
        self.terms: ControllerTerms | None = None

    def _u_at(self, t: float) -> np.ndarray:
        u = np.zeros(3)
        for t_apply, cmd in self._history:
            if t_apply <= t:
                u = cmd
            else:
                break
        return u

    def _propagate(self, x: np.ndarray, P: np.ndarray | None, t0: float, t1: float):
        """Integrate (p, v, a, b) from t0 to t1 under the command history."""
        o = self.options
        times = [t0] + [ta for ta, _ in self._history if t0 < ta < t1] + [t1]
        for ta, tb in zip(times[:-1], times[1:], strict=True):
            dt = tb - ta
            if dt <= 0.0:
                continue
            F, Bd = self._disc(dt)
            u = self._u_at(ta)
            x = x @ F.T + np.outer(u, Bd)
            if P is not None:
                q = np.diag([0.0, o.accel_noise_m_s2**2 * dt, 0.0, o.bias_walk_m_s2**2 * dt])
                P = F @ P @ F.T + q
        return x, P

    def update(self, pose: PoseEstimate, goal: Goal) -> Setpoint:
        o = self.options
        if (
            not pose.valid
            or not np.all(np.isfinite(pose.p_BinW))
            or not np.all(np.isfinite(pose.q_WtoB_wxyz))
        ):
            return self._last
        t_m = pose.t
        t_now = pose.t_receive if pose.t_receive is not None else pose.t
        if self._t_filter is None:
            self.x[:, 0] = pose.p_BinW
            self._t_filter = t_m
        elif t_m <= self._t_filter:
            return self._last
        else:
            self.x, self.P = self._propagate(self.x, self.P, self._t_filter, t_m)
            self._t_filter = t_m
        # measurement update per axis, H = (1, 0, 0, 0)
        r2 = o.meas_std_m**2
        for i in range(3):
            P = self.P[i]
            s = P[0, 0] + r2
            k = P[:, 0] / s
            self.x[i] += k * (pose.p_BinW[i] - self.x[i, 0])
            self.P[i] = P - np.outer(k, P[0, :])
        x_pred, _ = self._propagate(self.x, None, t_m, t_now + o.actuation_delay_s)
        err = x_pred[:, 0] - np.asarray(goal.p_BinW, dtype=float)
        u = np.empty(3)
        for i, k in ((0, self.k_xy), (1, self.k_xy), (2, self.k_z)):
            u[i] = -(k[0] * err[i] + k[1] * x_pred[i, 1] + k[2] * x_pred[i, 2]) - x_pred[i, 3]
        np.clip(u, -o.max_accel_m_s2, o.max_accel_m_s2, out=u)
        self._history.append((t_now + o.actuation_delay_s, u.copy()))
        yaw = _yaw(pose.q_WtoB_wxyz)
        c, s = math.cos(yaw), math.sin(yaw)
        ax = c * u[0] + s * u[1]
        ay = -s * u[0] + c * u[1]
        lim = o.max_angle_deg
        pitch = max(-lim, min(lim, math.degrees(math.atan(ax / GRAVITY_M_S2))))
        roll = max(-lim, min(lim, -math.degrees(math.atan(ay / GRAVITY_M_S2))))
        thrust = o.hover_thrust_pwm + o.pwm_per_m_s2 * u[2]
        thrust = max(o.thrust_min_pwm, min(o.thrust_max_pwm, thrust))
        eyaw = wrap_deg(math.degrees(goal.yaw_rad - yaw))
        yawrate = max(-o.max_yawrate_deg_s, min(o.max_yawrate_deg_s, -o.kp_yaw_deg_s_deg * eyaw))
        kx = self.k_xy
        self.terms = ControllerTerms(
            t_m,
            p={
                a: float(-kk[0] * err[i])
                for i, (a, kk) in enumerate((("x", kx), ("y", kx), ("z", self.k_z)))
            },
            i={a: float(-x_pred[i, 3]) for i, a in enumerate("xyz")},
            d={
                a: float(-kk[1] * x_pred[i, 1])
                for i, (a, kk) in enumerate((("x", kx), ("y", kx), ("z", self.k_z)))
            },
        )
        self._last = Setpoint(t_now, roll, pitch, yawrate, int(thrust))
        return self._last


def _yaw(q: np.ndarray) -> float:
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
