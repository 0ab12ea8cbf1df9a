"""Ground truth sampled during a flight, for the sources' scoring.

``ctx.truth()`` is the true pose now in simulation and the latest truth-stream pose on hardware
(NaNs before the first, or without a truth stream). :class:`TruthLog` keeps the finite samples,
at the truth's own times, and interpolates them; without any it scores nothing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TruthFn = Callable[[], tuple[float, np.ndarray, np.ndarray]]


def finite_truth(sample: tuple[float, np.ndarray, np.ndarray]) -> bool:
    _, p, q = sample
    return bool(np.all(np.isfinite(p)) and np.all(np.isfinite(q)))


class TruthLog:
    """Positions (and attitudes) from ``truth()``, a new sample at most every ``min_dt_s``."""

    def __init__(self, truth: TruthFn, min_dt_s: float = 0.0) -> None:
        self._truth = truth
        self._min_dt = min_dt_s
        self.t: list[float] = []
        self.p: list[np.ndarray] = []
        self.q: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.t)

    def sample(self) -> None:
        """Log the truth now, if it is newer than the last sample by more than ``min_dt_s``."""
        s = self._truth()
        t, p, q = s
        if (self.t and not t > self.t[-1] + self._min_dt) or not finite_truth(s):
            return
        self.t.append(float(t))
        self.p.append(np.asarray(p, float).copy())
        self.q.append(np.asarray(q, float).copy())

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) times and (N, 3) positions."""
        return np.asarray(self.t, float), np.asarray(self.p, float).reshape(-1, 3)

    def position_at(self, t: np.ndarray | float) -> np.ndarray:
        """Positions linearly interpolated at ``t`` (held outside the logged span)."""
        tt, pp = self.positions()
        return np.stack([np.interp(t, tt, pp[:, i]) for i in range(3)], axis=-1)

    def pose_at(self, t: float) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t, interpolated position, nearest attitude), or None before two samples."""
        if len(self.t) < 2 or not self.t[0] <= t <= self.t[-1]:
            return None
        i = int(np.argmin(np.abs(np.asarray(self.t) - t)))
        return float(t), self.position_at(t), self.q[i].copy()
