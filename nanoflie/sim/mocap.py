"""A motion-capture pose source with configurable rate, lag, Gaussian noise and dropouts."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from nanoflie.core.messages import PoseEstimate
from nanoflie.sim.options import MocapOptions


class MocapSource:
    """Samples the true pose at ``rate_hz``; samples arrive ``lag_s`` later."""

    name = "mocap"

    def __init__(
        self,
        opts: MocapOptions,
        rng: np.random.Generator,
        truth: Callable[[], tuple[float, np.ndarray, np.ndarray]],
    ):
        self.opts = opts
        self.rng = rng
        self._truth = truth
        self.period = 1.0 / opts.rate_hz
        self._k = 1
        self.next_sample_t = self.period
        self._queue: deque[PoseEstimate] = deque()
        self.dropped = 0
        self.occluded = 0

    def sample(self) -> None:
        """Take the sample due now (call when sim time reaches ``next_sample_t``)."""
        t, p, q = self._truth()
        o = self.opts
        self._k += 1
        self.next_sample_t = self._k * self.period
        if o.outages_s and any(t0 <= t < t1 for t0, t1 in o.outages_s):
            self.occluded += 1
            return
        if o.dropout > 0.0 and self.rng.random() < o.dropout:
            self.dropped += 1
            return
        noise = self.rng.standard_normal(4)
        p_meas = p + o.noise_std_m * noise[:3]
        q_meas = _yaw_perturb(q, np.deg2rad(o.noise_yaw_deg) * noise[3])
        lag = o.lag_s + (
            o.lag_jitter_s * abs(self.rng.standard_normal()) if o.lag_jitter_s else 0.0
        )
        self._queue.append(PoseEstimate(t, p_meas, q_meas, "mocap", True, t + lag))

    def next_arrival_t(self) -> float:
        return self._queue[0].t_receive if self._queue else float("inf")

    def poses(self, t_now: float) -> list[PoseEstimate]:
        out = []
        q = self._queue
        while q and q[0].t_receive <= t_now + 1e-12:
            out.append(q.popleft())
        return out


def _yaw_perturb(q_wxyz: np.ndarray, dyaw: float) -> np.ndarray:
    c, s = np.cos(dyaw / 2), np.sin(dyaw / 2)
    w, x, y, z = q_wxyz
    # q_dz * q  (rotation about world z applied on the left)
    return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])
