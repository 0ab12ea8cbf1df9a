"""Constant-velocity Kalman filter for the Kinect position, with chi-square gating.

Beyond the thesis (its sec. 8 "future work" asks for a Kalman or particle filter). State
[p_W, v_W] (6); white-acceleration process noise; position measurements. A measurement whose
squared Mahalanobis distance exceeds the chi-square quantile (3 dof) at ``gate_probability``
is rejected as a false positive. Without accepted measurements the filter predicts for up to
``max_coast_s``, then reports itself lost and re-initialises on the next detection.

``prediction: imu`` (opt-in) changes only the delivered pose, not the gating: see
:class:`~nanoflie.estimation.kinect.tracker.KinectTracker` and docs/kinect.md, "IMU-aided
prediction".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import gammaincinv

from nanoflie.estimation.kinect.options import FilterOptions


@dataclass(frozen=True, slots=True)
class FilterState:
    t: float
    p_W: np.ndarray  # (3,)
    v_W: np.ndarray  # (3,)
    P: np.ndarray  # (6, 6)


def cv_predict(state: FilterState, t: float, accel_sigma: float) -> FilterState:
    """Propagate a constant-velocity state to time ``t`` (t may equal state.t)."""
    dt = float(t - state.t)
    if dt <= 0.0:
        return state
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    q = accel_sigma**2
    Q = np.zeros((6, 6))
    Q[:3, :3] = 0.25 * dt**4 * q * np.eye(3)
    Q[:3, 3:] = Q[3:, :3] = 0.5 * dt**3 * q * np.eye(3)
    Q[3:, 3:] = dt**2 * q * np.eye(3)
    x = F @ np.concatenate([state.p_W, state.v_W])
    return FilterState(t=float(t), p_W=x[:3], v_W=x[3:], P=F @ state.P @ F.T + Q)


def mahalanobis2(state: FilterState, z_W: np.ndarray, meas_sigma: float) -> float:
    """Squared Mahalanobis distance of a position measurement from the predicted position."""
    S = state.P[:3, :3] + meas_sigma**2 * np.eye(3)
    r = np.asarray(z_W, float) - state.p_W
    return float(r @ np.linalg.solve(S, r))


def cv_update(state: FilterState, z_W: np.ndarray, meas_sigma: float) -> FilterState:
    """Kalman update with a position measurement (Joseph form)."""
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    R = meas_sigma**2 * np.eye(3)
    S = H @ state.P @ H.T + R
    K = np.linalg.solve(S, H @ state.P).T
    x = np.concatenate([state.p_W, state.v_W])
    x = x + K @ (np.asarray(z_W, float) - state.p_W)
    IKH = np.eye(6) - K @ H
    P = IKH @ state.P @ IKH.T + K @ R @ K.T
    return FilterState(t=state.t, p_W=x[:3], v_W=x[3:], P=P)


class PositionFilter:
    """Gated constant-velocity filter over time-stamped position candidates."""

    def __init__(self, opts: FilterOptions | None = None) -> None:
        self.opts = opts or FilterOptions()
        # chi-square quantile with 3 dof: 2 P^-1(3/2, p) (scipy.stats costs 0.5 s to import)
        self.gate = float(2.0 * gammaincinv(1.5, self.opts.gate_probability))
        self.state: FilterState | None = None
        self.t_last_update: float | None = None
        self.rejected = 0
        self.inits = 0  # (re-)initialisations: a new track starts

    @property
    def initialized(self) -> bool:
        return self.state is not None

    def reset(self) -> None:
        self.state = None
        self.t_last_update = None

    def _init(self, t: float, z_W: np.ndarray) -> None:
        o = self.opts
        P = np.diag([o.meas_sigma_m**2] * 3 + [o.init_velocity_sigma_m_s**2] * 3)
        self.state = FilterState(
            t=float(t), p_W=np.asarray(z_W, float).copy(), v_W=np.zeros(3), P=P
        )
        self.t_last_update = float(t)
        self.inits += 1

    def step(self, t: float, candidates_W: list[np.ndarray]) -> int | None:
        """Predict to ``t`` and update with the best gated candidate; return its index.

        Uninitialised (or lost), the first candidate initialises the filter (put the preferred
        one first). Returns None when no candidate was used.
        """
        o = self.opts
        if self.state is not None and self.t_last_update is not None:
            if t - self.t_last_update > o.max_coast_s:
                self.reset()
        if self.state is None:
            if not candidates_W:
                return None
            self._init(t, candidates_W[0])
            return 0
        pred = cv_predict(self.state, t, o.accel_sigma_m_s2)
        self.state = pred
        best, best_d2 = None, self.gate
        for i, z in enumerate(candidates_W):
            d2 = mahalanobis2(pred, z, o.meas_sigma_m)
            if d2 <= best_d2:
                best, best_d2 = i, d2
        if best is None:
            self.rejected += len(candidates_W)
            return None
        self.state = cv_update(pred, candidates_W[best], o.meas_sigma_m)
        self.t_last_update = float(t)
        return best

    def valid_at(self, t: float) -> bool:
        return (
            self.state is not None
            and self.t_last_update is not None
            and t - self.t_last_update <= self.opts.max_coast_s + self.opts.output_lead_s
        )

    def predict_position(self, t: float) -> np.ndarray:
        """Position extrapolated to ``t`` (no change to the filter)."""
        if self.state is None:
            return np.full(3, np.nan)
        return self.state.p_W + self.state.v_W * (t - self.state.t)
