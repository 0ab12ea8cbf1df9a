"""The Crazyradio link: setpoint latency, packet loss and a throughput cap (thesis Table 7.2).

One-way delay is 6.4 +/- 2.2 ms at 1400 B/s down and 1500 B/s up; past about 5,900 B/s of
downlink the radio queues and the delay rises towards 38 ms. Packets keep their order.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

import numpy as np

from nanoflie.sim.options import LinkOptions

T = TypeVar("T")




#: Draws per block: 2048 normals (the delay), then 2048 uniforms (the loss).
LINK_BLOCK = 2048
# The scalar state ``DelayLine.s``: the next draw, packets sent and lost, the last arrival, the
# extra latency of a loaded radio, then the options: loss, minimum, mean and spread of the delay.
L_I, L_SENT, L_LOST, L_LAST, L_EXTRA, L_LOSS, L_MIN, L_MEAN, L_STD, L_SIZE = range(10)


class DelayLine(Generic[T]):
    """An ordered queue with random per-item delay and loss.

    Its scalar state lives in the float array ``s`` (layout ``L_*``) and its draws in two
    blocks filled in place, so that a compiled loop (:mod:`nanoflie.sim.fast_step`) can push
    as :meth:`push` does.
    """

    def __init__(self, opts: LinkOptions, rng: np.random.Generator):
        self.opts = opts
        self.rng = rng
        self._q: deque[tuple[float, T]] = deque()
        self.s = np.zeros(L_SIZE)
        self.s[L_I] = LINK_BLOCK  # no draws yet
        self.s[L_LAST] = -1.0
        self.s[L_LOSS:] = opts.loss, opts.latency_min_s, opts.latency_mean_s, opts.latency_std_s
        self._noise = np.empty(LINK_BLOCK)
        self._u = np.empty(LINK_BLOCK)

    _i = property(lambda self: int(self.s[L_I]), lambda self, x: self.s.__setitem__(L_I, x))
    sent = property(lambda self: int(self.s[L_SENT]), lambda self, x: self.s.__setitem__(L_SENT, x))
    lost = property(lambda self: int(self.s[L_LOST]), lambda self, x: self.s.__setitem__(L_LOST, x))
    _last_arrival = property(
        lambda self: float(self.s[L_LAST]), lambda self, x: self.s.__setitem__(L_LAST, x)
    )
    extra_latency_s = property(
        lambda self: float(self.s[L_EXTRA]), lambda self, x: self.s.__setitem__(L_EXTRA, x)
    )

    def refill(self) -> None:
        """The next block of draws (the first, or the used one replaced)."""
        self.rng.standard_normal(out=self._noise)
        self.rng.random(out=self._u)
        self.s[L_I] = 0.0

    def _draw(self) -> tuple[float, float]:
        s = self.s
        if s[L_I] >= LINK_BLOCK:
            self.refill()
        i = int(s[L_I])
        s[L_I] = i + 1
        return float(self._noise[i]), float(self._u[i])

    def push(self, t: float, item: T) -> None:
        n, u = self._draw()
        s = self.s
        s[L_SENT] += 1.0
        if u < s[L_LOSS]:
            s[L_LOST] += 1.0
            return
        last, extra, lo, mean, std = s[L_LAST], s[L_EXTRA], s[L_MIN], s[L_MEAN], s[L_STD]
        delay = float(max(lo, mean + std * n) + extra)
        arrival = float(max(t + delay, last))
        s[L_LAST] = arrival
        self._q.append((arrival, item))

    def pop_ready(self, t: float) -> list[T]:
        q = self._q
        out = []
        while q and q[0][0] <= t:
            out.append(q.popleft()[1])
        return out

    def next_arrival(self) -> float:
        return self._q[0][0] if self._q else float("inf")

    def set_downlink_load(self, bytes_per_s: float) -> None:
        """Past the cap the radio queues: the delay rises linearly to the congested value."""
        o = self.opts
        over = (bytes_per_s - o.throughput_cap_b_s) / o.throughput_cap_b_s
        if over <= 0.0:
            self.extra_latency_s = 0.0
        else:
            self.extra_latency_s = min(1.0, over * 4.0) * (o.congested_latency_s - o.latency_mean_s)
