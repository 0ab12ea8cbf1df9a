"""Time alignment of the IMU attitude with the frames, and the map scale (thesis 6.6.4-6.6.5).

* :class:`AttitudeBuffer` keeps the onboard attitude estimates (onboard timestamps) and
  interpolates them (slerp) to a frame's capture time, which the host estimates as
  ``t_receive - capture_lag_s`` (thesis Table 7.3: 21 ms).
* :class:`BaroBuffer` keeps barometric altitudes, of the flying vehicle and of an optional
  static reference barometer, and gives the mean altitude over a window; the difference of two
  vehicles' altitudes cancels the weather (eq. 6.10-6.11).
* :func:`map_scale`: the metric scale of the first baseline. ``baro`` sets its vertical
  component to the barometric altitude difference (eq. 6.12); ``fixed_baseline`` sets its
  length to ``baseline_m`` (the known lift of the start procedure); ``scene_depth`` sets the
  median depth of the first map's points to ``scene_depth_m``; ``imu`` starts with the
  fallback's and replaces it by the visual-inertial alignment's (vislam/imu_scale.py).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from nanoflie.core.geometry.rotation import slerp
from nanoflie.estimation.vislam.options import ScaleOptions


class AttitudeBuffer:
    """Timestamped onboard attitudes q_WtoB (w, x, y, z), interpolated on request."""

    def __init__(self, horizon_s: float = 5.0, max_extrapolation_s: float = 0.05):
        self._t: deque[float] = deque()
        self._q: deque[np.ndarray] = deque()
        self.horizon_s = horizon_s
        self.max_extrapolation_s = max_extrapolation_s

    def add(self, t: float, q_wxyz: np.ndarray) -> None:
        if self._t and t <= self._t[-1]:
            return
        q = np.asarray(q_wxyz, float)
        if self._q and float(q @ self._q[-1]) < 0.0:
            q = -q  # keep the hemisphere for slerp
        self._t.append(float(t))
        self._q.append(q)
        while self._t and self._t[0] < t - self.horizon_s:
            self._t.popleft()
            self._q.popleft()

    def __len__(self) -> int:
        return len(self._t)

    def at(self, t: float) -> np.ndarray | None:
        """q_WtoB at ``t``; None outside the buffer (beyond the allowed extrapolation)."""
        if not self._t:
            return None
        ts = self._t
        if t <= ts[0]:
            return self._q[0].copy() if ts[0] - t <= self.max_extrapolation_s else None
        if t >= ts[-1]:
            return self._q[-1].copy() if t - ts[-1] <= self.max_extrapolation_s else None
        k = bisect.bisect_right(ts, t)
        t0, t1 = ts[k - 1], ts[k]
        u = (t - t0) / (t1 - t0)
        return slerp(self._q[k - 1], self._q[k], np.array([u]))[0]


class BaroBuffer:
    """Barometric altitudes (m ASL) of the vehicle and of the optional reference barometer."""

    def __init__(self, horizon_s: float = 60.0):
        self.horizon_s = horizon_s
        self._own: deque[tuple[float, float]] = deque()
        self._ref: deque[tuple[float, float]] = deque()

    def add(self, t: float, asl_m: float, reference: bool = False) -> None:
        buf = self._ref if reference else self._own
        buf.append((float(t), float(asl_m)))
        while buf and buf[0][0] < t - self.horizon_s:
            buf.popleft()

    @property
    def has_data(self) -> bool:
        return bool(self._own)

    @staticmethod
    def _mean(buf: deque[tuple[float, float]], t: float, window_s: float) -> float | None:
        vals = [a for (tt, a) in buf if t - window_s <= tt <= t]
        return float(np.mean(vals)) if vals else None

    def altitude(self, t: float, window_s: float) -> float | None:
        """Mean altitude over ``[t - window_s, t]``, relative to the reference when present."""
        own = self._mean(self._own, t, window_s)
        if own is None:
            return None
        ref = self._mean(self._ref, t, window_s)
        return own - ref if ref is not None else own


@dataclass(frozen=True)
class ScaleResult:
    scale: float
    method: str
    dz_baro_m: float | None = None


def map_scale(opts: ScaleOptions, t_unit_S: np.ndarray, depths: np.ndarray,
              dz_baro_m: float | None) -> ScaleResult:
    """Metric scale for a unit first baseline ``t_unit_S`` (gravity-aligned, z up)."""
    method = opts.method
    if method == "imu":  # the provisional scale; the IMU's comes later (vislam/imu_scale.py)
        method = opts.fallback
    if method == "baro":
        tz = float(t_unit_S[2])
        if dz_baro_m is not None and abs(tz) >= opts.min_vertical_frac:
            s = dz_baro_m / tz
            if s > 0 and math.isfinite(s):
                return ScaleResult(s, "baro", dz_baro_m)
        method = opts.fallback
    if method == "scene_depth" and len(depths):
        return ScaleResult(opts.scene_depth_m / float(np.median(depths)), "scene_depth",
                           dz_baro_m)
    return ScaleResult(opts.baseline_m / float(np.linalg.norm(t_unit_S)), "fixed_baseline",
                       dz_baro_m)
