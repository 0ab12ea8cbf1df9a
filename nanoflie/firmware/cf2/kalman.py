"""The current firmware's extended Kalman filter (``estimator_kalman.c``, ``kalman_core.c``,
``mm_position.c``, ``mm_pose.c``, ``kalman_supervisor.c``).

The error-state EKF of Mueller, Hamer and D'Andrea (2015) as the firmware writes it. Its state
is the position in the world frame (x, y, z), the velocity in the body frame (px, py, pz) and
an attitude error (d0, d1, d2) that each finalisation folds into the attitude quaternion
``q`` (w, x, y, z) and zeroes. The task (:class:`KalmanEstimator`) runs once per stabilizer
step: it predicts at 100 Hz on the averaged IMU samples (``axis3fSubSampler``), adds process
noise for the time since its last run, applies the queued measurements (external position,
external pose) as scalar updates, finalises, and resets itself when the state leaves its
bounds (100 m, 10 m/s). Flying (the supervisor's view) selects the thrust-only prediction.

The firmware computes in float32 with CMSIS functions; here the same formulas run in float64.
The simulated loop ticks at 500 Hz; the process noise is added in 1 ms steps, as the
firmware's 1 kHz task adds it, so its spectral density is the firmware's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nanoflie.firmware.cf2.types import Attitude, Quaternion, State, Vec3

GRAVITY = 9.81  # GRAVITY_MAGNITUDE
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
MAX_COVARIANCE = 100.0
MIN_COVARIANCE = 1e-6
EPS = 1e-6
PREDICT_RATE_HZ = 100
MEASUREMENT_QUEUE_SIZE = 20
X, Y, Z, PX, PY, PZ, D0, D1, D2 = range(9)
DIM = 9
_DIAG = np.diag_indices(DIM)


@dataclass
class KalmanParams:
    """``kalmanCoreParams_t`` with the CF2's defaults (``kalman_core_params_defaults.h``)."""

    stdDevInitialPosition_xy: float = 100.0
    stdDevInitialPosition_z: float = 1.0
    stdDevInitialVelocity: float = 0.01
    stdDevInitialAttitude_rollpitch: float = 0.01
    stdDevInitialAttitude_yaw: float = 0.01
    procNoiseAcc_xy: float = 0.5
    procNoiseAcc_z: float = 1.0
    procNoiseVel: float = 0.0
    procNoisePos: float = 0.0
    procNoiseAtt: float = 0.0
    measNoiseBaro: float = 2.0
    measNoiseGyro_rollpitch: float = 0.1
    measNoiseGyro_yaw: float = 0.1
    initialX: float = 0.0
    initialY: float = 0.0
    initialZ: float = 0.0
    initialYaw: float = 0.0
    attitudeReversion: float = 0.001
    dragB_x: float = 0.0
    dragB_y: float = 0.0
    dragB_z: float = 0.0
    cop_x: float = 0.0
    cop_y: float = 0.0
    cop_z: float = 0.0


def _bound_covariance(P: np.ndarray, add: np.ndarray | None = None) -> None:
    """Symmetrise, add ``add``, and bound ``P`` in place as the firmware's loops do: NaN or
    above 100 becomes 100, a variance under 1e-6 becomes 1e-6."""
    p = P + P.T
    p *= 0.5
    if add is not None:
        p += add
    np.fmin(p, MAX_COVARIANCE, out=P)  # fmin also turns NaN into the bound
    P[_DIAG] = np.fmax(P[_DIAG], MIN_COVARIANCE)


def _qmul(dq: tuple[float, float, float, float], q: np.ndarray) -> np.ndarray:
    """The firmware's quaternion product dq * q, (w, x, y, z)."""
    a0, a1, a2, a3 = dq
    return np.array(
        [
            a0 * q[0] - a1 * q[1] - a2 * q[2] - a3 * q[3],
            a1 * q[0] + a0 * q[1] + a3 * q[2] - a2 * q[3],
            a2 * q[0] - a3 * q[1] + a0 * q[2] + a1 * q[3],
            a3 * q[0] + a2 * q[1] - a1 * q[2] + a0 * q[3],
        ]
    )


def _attitude_rotation(d0: float, d1: float, d2: float) -> np.ndarray:
    """The second-order rotation of the attitude-error covariance (both predict and
    finalise use it)."""
    A = np.eye(DIM)
    A[D0, D0] = 1 - d1 * d1 / 2 - d2 * d2 / 2
    A[D0, D1] = d2 + d0 * d1 / 2
    A[D0, D2] = -d1 + d0 * d2 / 2
    A[D1, D0] = -d2 + d0 * d1 / 2
    A[D1, D1] = 1 - d0 * d0 / 2 - d2 * d2 / 2
    A[D1, D2] = d0 + d1 * d2 / 2
    A[D2, D0] = d1 + d0 * d2 / 2
    A[D2, D1] = -d0 + d1 * d2 / 2
    A[D2, D2] = 1 - d0 * d0 / 2 - d1 * d1 / 2
    return A


class KalmanCore:
    """``kalmanCoreData_t`` and the functions on it."""

    def __init__(self, params: KalmanParams, now_ms: int):
        self.init(params, now_ms)

    def init(self, p: KalmanParams, now_ms: int) -> None:
        """``kalmanCoreInit``."""
        self.S = np.zeros(DIM)
        self.S[X], self.S[Y], self.S[Z] = p.initialX, p.initialY, p.initialZ
        self.initial_q = np.array(
            [math.cos(p.initialYaw / 2), 0.0, 0.0, math.sin(p.initialYaw / 2)]
        )
        self.q = self.initial_q.copy()
        self.R = np.eye(3)
        self.P = np.diag(
            [
                p.stdDevInitialPosition_xy**2,
                p.stdDevInitialPosition_xy**2,
                p.stdDevInitialPosition_z**2,
                p.stdDevInitialVelocity**2,
                p.stdDevInitialVelocity**2,
                p.stdDevInitialVelocity**2,
                p.stdDevInitialAttitude_rollpitch**2,
                p.stdDevInitialAttitude_rollpitch**2,
                p.stdDevInitialAttitude_yaw**2,
            ]
        )
        self.is_updated = False
        self.last_prediction_ms = now_ms
        self.last_process_noise_ms = now_ms

    # -- measurements ----------------------------------------------------------------------
    def scalar_update(self, h: np.ndarray, error: float, std: float) -> None:
        """``kalmanCoreScalarUpdate``: Joseph-form update with one scalar measurement."""
        P = self.P
        PHt = P @ h
        r = std * std
        hphr = r + float(h @ PHt)
        K = PHt / hphr
        self.S += K * error
        A = np.outer(K, h) - np.eye(DIM)
        P[:] = A @ P @ A.T
        _bound_covariance(P, np.outer(K, K) * r)
        self.is_updated = True

    def update_with_position(self, pos: tuple[float, float, float], std: float) -> None:
        """``kalmanCoreUpdateWithPosition``: x, y, z one after another."""
        for i in range(3):
            h = np.zeros(DIM)
            h[X + i] = 1.0
            self.scalar_update(h, pos[i] - self.S[X + i], std)

    def update_with_pose(
        self,
        pos: tuple[float, float, float],
        quat_xyzw: tuple[float, ...],
        std_pos: float,
        std_quat: float,
    ) -> None:
        """``kalmanCoreUpdateWithPose``: the position, then the small-angle attitude error."""
        self.update_with_position(pos, std_pos)
        qx, qy, qz, qw = quat_xyzw
        w0, x0, y0, z0 = self.q  # q_residual = q_measured * inverse(q_ekf)
        iw, ix, iy, iz = w0, -x0, -y0, -z0
        # math3d.h's qqmul(q_measured, qinv(q_ekf)), term by term
        rx = qw * ix + qz * iy - qy * iz + qx * iw
        ry = -qz * ix + qw * iy + qx * iz + qy * iw
        rz = qy * ix - qx * iy + qw * iz + qz * iw
        rw = -qx * ix - qy * iy - qz * iz + qw * iw
        err = (2.0 / rw * rx, 2.0 / rw * ry, 2.0 / rw * rz)
        for i in range(3):
            h = np.zeros(DIM)
            h[D0 + i] = 1.0
            self.scalar_update(h, err[i], std_quat)

    # -- prediction ------------------------------------------------------------------------
    def predict(
        self, p: KalmanParams, acc: np.ndarray, gyro: np.ndarray, now_ms: int, flying: bool
    ) -> None:
        """``kalmanCorePredict``: ``acc`` in m/s^2, ``gyro`` in rad/s (body frame)."""
        dt = (now_ms - self.last_prediction_ms) / 1000.0
        self._predict_covariance(p, gyro, dt, flying)
        self._predict_state(p, acc, gyro, dt, flying)
        self.last_prediction_ms = now_ms

    def _predict_covariance(
        self, p: KalmanParams, gyro: np.ndarray, dt: float, flying: bool
    ) -> None:
        S, R = self.S, self.R
        gx, gy, gz = gyro
        A = _attitude_rotation(gx * dt / 2, gy * dt / 2, gz * dt / 2)
        A[X : Z + 1, PX : PZ + 1] = R * dt
        for i in range(3):
            A[X + i, D0] = (S[PY] * R[i, 2] - S[PZ] * R[i, 1]) * dt
            A[X + i, D1] = (-S[PX] * R[i, 2] + S[PZ] * R[i, 0]) * dt
            A[X + i, D2] = (S[PX] * R[i, 1] - S[PY] * R[i, 0]) * dt
        drag = (p.dragB_x, p.dragB_y, p.dragB_z) if flying else (0.0, 0.0, 0.0)
        A[PX, PX], A[PY, PY], A[PZ, PZ] = 1 - dt * drag[0], 1 - dt * drag[1], 1 - dt * drag[2]
        A[PY, PX], A[PZ, PX] = -gz * dt, gy * dt
        A[PX, PY], A[PZ, PY] = gz * dt, -gx * dt
        A[PX, PZ], A[PY, PZ] = -gy * dt, gx * dt
        g = GRAVITY * dt
        A[PX, D0], A[PY, D0], A[PZ, D0] = 0.0, -g * R[2, 2], g * R[2, 1]
        A[PX, D1], A[PY, D1], A[PZ, D1] = g * R[2, 2], 0.0, -g * R[2, 0]
        A[PX, D2], A[PY, D2], A[PZ, D2] = -g * R[2, 1], g * R[2, 0], 0.0
        self.P[:] = A @ self.P @ A.T

    def _predict_state(
        self, p: KalmanParams, acc: np.ndarray, gyro: np.ndarray, dt: float, flying: bool
    ) -> None:
        S, R = self.S, self.R
        gx, gy, gz = gyro
        dt2 = dt * dt
        ax, ay, az = (0.0, 0.0, acc[2]) if flying else (acc[0], acc[1], acc[2])
        d = np.array(
            [S[PX] * dt + ax * dt2 / 2, S[PY] * dt + ay * dt2 / 2, S[PZ] * dt + az * dt2 / 2]
        )
        S[X : Z + 1] += R @ d
        S[Z] -= GRAVITY * dt2 / 2
        vx, vy, vz = S[PX], S[PY], S[PZ]
        if flying:
            cx = vx + gy * p.cop_z - gz * p.cop_y
            cy = vy + gz * p.cop_x - gx * p.cop_z
            cz = vz + gx * p.cop_y - gy * p.cop_x
            S[PX] += dt * (gz * vy - gy * vz - GRAVITY * R[2, 0] - p.dragB_x * cx)
            S[PY] += dt * (-gz * vx + gx * vz - GRAVITY * R[2, 1] - p.dragB_y * cy)
            S[PZ] += dt * (az + gy * vx - gx * vy - GRAVITY * R[2, 2] - p.dragB_z * cz)
        else:
            S[PX] += dt * (ax + gz * vy - gy * vz - GRAVITY * R[2, 0])
            S[PY] += dt * (ay - gz * vx + gx * vz - GRAVITY * R[2, 1])
            S[PZ] += dt * (az + gy * vx - gx * vy - GRAVITY * R[2, 2])
        w = gyro * dt
        angle = math.sqrt(float(w @ w)) + EPS
        ca, sa = math.cos(angle / 2), math.sin(angle / 2)
        q = _qmul((ca, sa * w[0] / angle, sa * w[1] / angle, sa * w[2] / angle), self.q)
        if not flying:
            keep = 1.0 - p.attitudeReversion
            q = keep * q + p.attitudeReversion * self.initial_q
        self.q = q / (math.sqrt(float(q @ q)) + EPS)
        self.is_updated = True

    def add_process_noise(self, p: KalmanParams, now_ms: int) -> None:
        """``kalmanCoreAddProcessNoise``, in 1 ms steps (the firmware's task rate)."""
        steps = now_ms - self.last_process_noise_ms
        if steps <= 0:
            return
        dt = 0.001
        pos_xy = (p.procNoiseAcc_xy * dt * dt + p.procNoiseVel * dt + p.procNoisePos) ** 2
        pos_z = (p.procNoiseAcc_z * dt * dt + p.procNoiseVel * dt + p.procNoisePos) ** 2
        vel_xy = (p.procNoiseAcc_xy * dt + p.procNoiseVel) ** 2
        vel_z = (p.procNoiseAcc_z * dt + p.procNoiseVel) ** 2
        att_rp = (p.measNoiseGyro_rollpitch * dt + p.procNoiseAtt) ** 2
        att_y = (p.measNoiseGyro_yaw * dt + p.procNoiseAtt) ** 2
        add = np.array([pos_xy, pos_xy, pos_z, vel_xy, vel_xy, vel_z, att_rp, att_rp, att_y])
        # One bound after ``steps`` additions equals a bound after each: the additions are
        # positive and the bounds monotone.
        P = self.P
        P[_DIAG] += steps * add
        _bound_covariance(P)
        self.last_process_noise_ms = now_ms

    # -- finalisation and output -----------------------------------------------------------
    def finalize(self) -> bool:
        """``kalmanCoreFinalize``: fold the attitude error into ``q``, refresh ``R``."""
        if not self.is_updated:
            return False
        v0, v1, v2 = self.S[D0], self.S[D1], self.S[D2]
        big = abs(v0) > 0.1e-3 or abs(v1) > 0.1e-3 or abs(v2) > 0.1e-3
        if big and abs(v0) < 10 and abs(v1) < 10 and abs(v2) < 10:
            angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) + EPS
            ca, sa = math.cos(angle / 2), math.sin(angle / 2)
            q = _qmul((ca, sa * v0 / angle, sa * v1 / angle, sa * v2 / angle), self.q)
            self.q = q / (math.sqrt(float(q @ q)) + EPS)
            A = _attitude_rotation(v0 / 2, v1 / 2, v2 / 2)
            self.P[:] = A @ self.P @ A.T
        self.R = rotation_from_q(self.q)
        self.S[D0 : D2 + 1] = 0.0
        _bound_covariance(self.P)
        self.is_updated = False
        return True

    def externalize(self, acc_g: np.ndarray) -> State:
        """``kalmanCoreExternalizeState``: ``acc_g`` the latest accelerometer sample in g."""
        S, R = self.S.tolist(), self.R.tolist()
        w, x, y, z = self.q.tolist()
        px, py, pz = S[PX], S[PY], S[PZ]
        ax, ay, az = (float(a) for a in acc_g)
        v = [R[i][0] * px + R[i][1] * py + R[i][2] * pz for i in range(3)]
        a = [R[i][0] * ax + R[i][1] * ay + R[i][2] * az for i in range(3)]
        yaw = math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)
        sp = -2 * (x * z - w * y)
        pitch = math.asin(max(-1.0, min(1.0, sp)))
        roll = math.atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z)
        return State(
            Attitude(roll * RAD_TO_DEG, -pitch * RAD_TO_DEG, yaw * RAD_TO_DEG),
            Quaternion(x, y, z, w),
            Vec3(S[X], S[Y], S[Z]),
            Vec3(v[0], v[1], v[2]),
            Vec3(a[0], a[1], a[2] - 1.0),
        )


def rotation_from_q(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * x * y - 2 * w * z, 2 * x * z + 2 * w * y],
            [2 * x * y + 2 * w * z, w * w - x * x + y * y - z * z, 2 * y * z - 2 * w * x],
            [2 * x * z - 2 * w * y, 2 * y * z + 2 * w * x, w * w - x * x - y * y + z * z],
        ]
    )


class KalmanEstimator:
    """The Kalman task (``estimator_kalman.c``) around :class:`KalmanCore`.

    Feed the IMU with :meth:`add_imu` (g and deg/s, as ``sensorData``) and the external
    position or pose with :meth:`enqueue_position` / :meth:`enqueue_pose`; :meth:`step`
    is ``estimatorKalman`` plus one run of the task.
    """

    def __init__(self, now_ms: int = 0, log=lambda s: None):
        self.params = KalmanParams()
        self.max_position = 100.0  # kalman.maxPos
        self.max_velocity = 10.0  # kalman.maxVel
        self.reset_estimation = 0  # kalman.resetEstimation
        self.robust_tdoa = self.robust_twr = 0  # declared; no TDoA/TWR in the simulator
        self._log = log
        self._warning_block_ms = 0
        self.queue: list[tuple] = []
        self.dropped = 0
        self.state = State()
        self.init(now_ms)

    def init(self, now_ms: int) -> None:
        """``estimatorKalmanInit``."""
        self._acc_sum, self._gyro_sum, self._n = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0
        self._acc_sub, self._gyro_sub = np.zeros(3), np.zeros(3)
        self.acc_latest: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.gyro_latest: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.core = KalmanCore(self.params, now_ms)
        self._next_prediction_ms = now_ms

    def add_imu(
        self, acc_g: tuple[float, float, float], gyro_deg: tuple[float, float, float]
    ) -> None:
        """One IMU sample into the subsamplers (the task's accelerometer and gyro queue)."""
        a, g = self._acc_sum, self._gyro_sum
        a[0] += acc_g[0]
        a[1] += acc_g[1]
        a[2] += acc_g[2]
        g[0] += gyro_deg[0]
        g[1] += gyro_deg[1]
        g[2] += gyro_deg[2]
        self._n += 1
        self.acc_latest, self.gyro_latest = acc_g, gyro_deg

    def _enqueue(self, m: tuple) -> None:
        if len(self.queue) >= MEASUREMENT_QUEUE_SIZE:
            self.dropped += 1
            return
        self.queue.append(m)

    def enqueue_position(self, x: float, y: float, z: float, std: float) -> None:
        if not all(math.isfinite(v) for v in (x, y, z, std)):
            self.dropped += 1  # never into the state (the stack refuses these first)
            return
        self._enqueue(("position", (x, y, z), std))

    def enqueue_pose(
        self,
        pos: tuple[float, float, float],
        quat_xyzw: tuple[float, ...],
        std_pos: float,
        std_quat: float,
    ) -> None:
        if not all(math.isfinite(v) for v in (*pos, *quat_xyzw, std_pos, std_quat)):
            self.dropped += 1
            return
        self._enqueue(("pose", pos, quat_xyzw, std_pos, std_quat))

    def step(self, now_ms: int, flying: bool) -> State:
        """The state as of the task's last run (what the stabilizer copies), then one run."""
        out = self.state
        self._run(now_ms, flying)
        return out

    def _run(self, now_ms: int, flying: bool) -> None:
        if self.reset_estimation:
            self.init(now_ms)
            self.reset_estimation = 0
        core, p = self.core, self.params
        if now_ms >= self._next_prediction_ms:
            if self._n > 0:
                self._acc_sub = np.array(self._acc_sum) * GRAVITY / self._n
                self._gyro_sub = np.array(self._gyro_sum) * DEG_TO_RAD / self._n
                self._acc_sum, self._gyro_sum, self._n = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0
            core.predict(p, self._acc_sub, self._gyro_sub, now_ms, flying)
            self._next_prediction_ms = now_ms + 1000 // PREDICT_RATE_HZ
        core.add_process_noise(p, now_ms)
        queue, self.queue = self.queue, []
        for m in queue:
            if m[0] == "position":
                core.update_with_position(m[1], m[2])
            else:
                core.update_with_pose(m[1], m[2], m[3], m[4])
        core.finalize()
        if not (np.isfinite(core.S).all() and np.isfinite(core.q).all()):
            # The C's bound checks let NaN through, and it stays for good; here a state
            # that is not finite is reset at once, so that none is ever externalized.
            self.init(now_ms)
            core = self.core
            if now_ms > self._warning_block_ms:
                self._warning_block_ms = now_ms + 2000
                self._log("ESTKALMAN: State not finite, resetting\n")
        if not self._within_bounds():
            self.reset_estimation = 1
            if now_ms > self._warning_block_ms:
                self._warning_block_ms = now_ms + 2000
                self._log("ESTKALMAN: State out of bounds, resetting\n")
        self.state = core.externalize(self.acc_latest)

    def _within_bounds(self) -> bool:
        """``kalmanSupervisorIsStateWithinBounds``."""
        S = self.core.S
        for i in range(3):
            if self.max_position > 0 and abs(S[X + i]) > self.max_position:
                return False
            if self.max_velocity > 0 and abs(S[PX + i]) > self.max_velocity:
                return False
        return True
