"""Lag compensation for flight on the VI-SLAM: the latest pose propagated to a future time.

The SLAM's pose refers to a frame's capture time ``t_c``; it reaches the controller about
40 ms later (capture lag plus host time), and the vehicle answers a new tilt command about
0.24 s after that. :class:`PosePredictor` hands the controller the SLAM's latest position
moved forward to ``t_arrival + lead_s``:

* ``velocity``: constant velocity all the way (the SLAM's own velocity, or the filter's);
* ``imu``: the onboard accelerometer, rotated by the onboard attitude and gravity removed,
  integrated from ``t_c`` to the newest IMU sample received, then constant velocity for the
  rest of the lead.

The velocity is either the SLAM's (an average of frame-to-frame differences) or that of
:class:`ImuVelocityFilter`, a position/velocity Kalman filter driven by the same
accelerations and corrected by the SLAM's positions at their capture times (a loosely
coupled VIO for the velocity only; the position handed on stays the SLAM's).
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Callable

import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2


class AccelBuffer:
    """Accelerations in a gravity-aligned frame (specific force rotated, g removed), in order.

    ``add(t, a_W)`` keeps samples for ``horizon_s``; sample k's acceleration is held from its
    time to the next sample's (zero-order hold, as the 100 Hz telemetry gives it).
    """

    def __init__(self, horizon_s: float = 2.0):
        self.horizon_s = horizon_s
        self.t: deque[float] = deque()
        self.a: deque[np.ndarray] = deque()

    def add(self, t: float, a_W: np.ndarray) -> None:
        if self.t and t <= self.t[-1]:
            return
        self.t.append(float(t))
        self.a.append(np.asarray(a_W, float))
        while self.t and self.t[0] < t - self.horizon_s:
            self.t.popleft()
            self.a.popleft()

    @property
    def t_last(self) -> float:
        return self.t[-1] if self.t else -np.inf

    def segments(self, t0: float, t1: float) -> list[tuple[float, np.ndarray]]:
        """(duration, acceleration) pieces covering [t0, min(t1, newest sample)]."""
        ts = self.t
        if not ts or t1 <= t0 or ts[-1] <= t0:
            return []
        t_end = min(t1, ts[-1])
        k = max(bisect.bisect_right(ts, t0) - 1, 0)
        out = []
        t = t0
        while t < t_end - 1e-12:
            nxt = ts[k + 1] if k + 1 < len(ts) else t_end
            seg_end = min(nxt, t_end)
            if seg_end > t:
                out.append((seg_end - t, self.a[k]))
                t = seg_end
            k += 1
            if k >= len(ts):
                break
        return out


def propagate(
    p: np.ndarray, v: np.ndarray, segments: list[tuple[float, np.ndarray]], t_cv: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate piecewise-constant accelerations, then constant velocity for ``t_cv`` s.

    Exact for a zero-order-hold acceleration: p += v dt + a dt^2 / 2, v += a dt per piece.
    """
    p = np.array(p, float)
    v = np.array(v, float)
    for dt, a in segments:
        p += v * dt + 0.5 * a * dt * dt
        v += a * dt
    return p + v * max(t_cv, 0.0), v


def accel_W(acc_B: np.ndarray, R_BtoW: np.ndarray, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Kinematic acceleration in a gravity-aligned frame (z up) from the body specific force."""
    a = R_BtoW @ np.asarray(acc_B, float)
    a[2] -= g
    return a


class ImuVelocityFilter:
    """Position/velocity Kalman filter: IMU accelerations in, SLAM positions as updates.

    The process noise ``accel_sigma`` covers the accelerometer noise and the tilt error of
    the onboard attitude (g times the tilt error); ``meas_sigma`` is the SLAM position noise.
    After a relocalisation (``rebase``) or a position more than ``gate_m`` from the prediction
    (a jump of the SLAM's pose) the position is taken as it is and the IMU-propagated velocity
    kept: the SLAM restarts its own velocity from zero then, which is wrong in mid-flight.
    After more than ``max_gap_s`` without positions the filter starts again from the SLAM's.
    """

    def __init__(
        self, accel_sigma: float, meas_sigma: float, gate_m: float, max_gap_s: float = 0.5
    ):
        self.accel_sigma = accel_sigma
        self.meas_sigma = meas_sigma
        self.gate_m = gate_m
        self.max_gap_s = max_gap_s
        self.rebases = 0
        self.starts = 0
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.x = np.zeros(6)
        self.P = np.eye(6)

    def _predict(self, dt: float, a: np.ndarray) -> None:
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        q = self.accel_sigma**2
        Q = np.zeros((6, 6))
        Q[:3, :3] = 0.25 * dt**4 * q * np.eye(3)
        Q[:3, 3:] = Q[3:, :3] = 0.5 * dt**3 * q * np.eye(3)
        Q[3:, 3:] = dt**2 * q * np.eye(3)
        self.x[:3] += self.x[3:] * dt + 0.5 * a * dt * dt
        self.x[3:] += a * dt
        self.P = F @ self.P @ F.T + Q

    def update(
        self,
        t: float,
        p_W: np.ndarray,
        v0_W: np.ndarray,
        segments: Callable[[float, float], list[tuple[float, np.ndarray]]],
        rebase: bool = False,
    ) -> np.ndarray:
        """Propagate to ``t`` through the accelerations ``segments(t0, t1)``, fuse ``p_W``.

        ``v0_W`` (the SLAM's velocity) starts the filter. Returns its velocity at ``t``.
        """
        p_W = np.asarray(p_W, float)
        if self.t is None or t <= self.t or t - self.t > self.max_gap_s:
            return self._start(t, p_W, v0_W)
        segs = segments(self.t, t)
        covered = sum(dt for dt, _ in segs)
        for dt, a in segs:
            self._predict(dt, a)
        if t - self.t - covered > 1e-9:  # no IMU yet for the tail: constant velocity
            self._predict(t - self.t - covered, np.zeros(3))
        self.t = float(t)
        r = p_W - self.x[:3]
        if rebase or float(np.linalg.norm(r)) > self.gate_m:
            self.rebases += 1
            self.x[:3] = p_W
            self.P[:3, :] = 0.0
            self.P[:, :3] = 0.0
            self.P[:3, :3] = self.meas_sigma**2 * np.eye(3)
            return self.x[3:].copy()
        S = self.P[:3, :3] + self.meas_sigma**2 * np.eye(3)
        K = np.linalg.solve(S, self.P[:3, :]).T
        self.x = self.x + K @ r
        IKH = np.eye(6) - K @ np.hstack([np.eye(3), np.zeros((3, 3))])
        self.P = IKH @ self.P @ IKH.T + self.meas_sigma**2 * (K @ K.T)
        return self.x[3:].copy()

    def _start(self, t: float, p_W: np.ndarray, v0_W: np.ndarray) -> np.ndarray:
        self.starts += 1
        self.t = float(t)
        self.x = np.concatenate([p_W, np.asarray(v0_W, float)])
        self.P = np.diag([self.meas_sigma**2] * 3 + [0.25] * 3)
        return self.x[3:].copy()


class PosePredictor:
    """The SLAM's latest position, propagated to a later time (see the module docstring).

    ``on_pose`` is called with each SLAM pose (capture time, world position, the SLAM's
    velocity in the world frame), ``on_imu`` with each IMU sample and the onboard rotation
    (body to the onboard attitude frame S) at its time, ``predict(t_target, t_now)`` returns
    the position at ``t_target`` from what was received by ``t_now`` (None without a usable
    pose). Accelerations are kept in S and turned into the world frame by ``R_StoW`` (the
    SLAM's constant yaw between the two, known once it has initialised) when they are used.
    The filter runs whatever ``velocity`` says, so that a flight can score every combination
    of ``mode`` and ``velocity`` on the same poses (``predict(..., mode=, velocity=)``).
    """

    def __init__(
        self,
        mode: str,
        velocity: str,
        max_age_s: float,
        accel_sigma: float = 1.0,
        meas_sigma: float = 0.01,
        gate_m: float = 0.3,
        gravity: float = GRAVITY_M_S2,
    ):
        self.mode = mode
        self.velocity = velocity
        self.max_age_s = max_age_s
        self.gravity = gravity
        self.accel = AccelBuffer()
        self.filter = ImuVelocityFilter(accel_sigma, meas_sigma, gate_m)
        self.t_pose: float | None = None
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.v_slam = np.zeros(3)
        self.v_filter = np.zeros(3)
        self.R_StoW = np.eye(3)
        self._rebase = False

    def reset(self) -> None:
        """Forget the pose (the SLAM lost track or relocalised); the filter rebases on the next."""
        self.t_pose = None
        self._rebase = True

    def on_imu(self, t: float, acc_B: np.ndarray, R_BtoS: np.ndarray | None) -> None:
        if R_BtoS is not None:
            self.accel.add(t, accel_W(acc_B, R_BtoS, self.gravity))

    def segments(self, t0: float, t1: float) -> list[tuple[float, np.ndarray]]:
        """World-frame acceleration pieces over [t0, min(t1, newest IMU sample)]."""
        return [(dt, self.R_StoW @ a) for dt, a in self.accel.segments(t0, t1)]

    def on_pose(
        self, t: float, p_W: np.ndarray, v_slam_W: np.ndarray, z_W: np.ndarray | None = None
    ) -> None:
        """A new pose to propagate from; ``z_W`` corrects the filter instead of ``p_W``.

        (The Kinect tracker propagates its own filter's position but corrects the IMU filter
        with the measurement itself, whose noise is independent from frame to frame.)
        """
        self.t_pose = float(t)
        self.p = np.asarray(p_W, float).copy()
        self.v_slam = np.asarray(v_slam_W, float).copy()
        rebase, self._rebase = self._rebase, False
        z = self.p if z_W is None else np.asarray(z_W, float)
        self.v_filter = self.filter.update(t, z, self.v_slam, self.segments, rebase)
        self.v = self.v_filter if self.velocity == "filter" else self.v_slam

    def predict(
        self, t_target: float, t_now: float, mode: str | None = None, velocity: str | None = None
    ) -> np.ndarray | None:
        """The position at ``t_target``; ``mode`` / ``velocity`` default to the predictor's."""
        if self.t_pose is None or t_now - self.t_pose > self.max_age_s:
            return None
        mode = mode or self.mode
        v = {"slam": self.v_slam, "filter": self.v_filter}[velocity or self.velocity]
        segs: list[tuple[float, np.ndarray]] = []
        if mode == "imu":
            segs = self.segments(self.t_pose, min(t_target, t_now))
        covered = sum(dt for dt, _ in segs)
        p, _ = propagate(self.p, v, segs, t_target - self.t_pose - covered)
        return p


def truth_velocity(t: np.ndarray, p: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Velocity of a sampled trajectory (central differences), interpolated at given times."""
    v = np.gradient(p, t, axis=0)

    def at(tq: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tq, t, v[:, i]) for i in range(3)], axis=-1)

    return at
