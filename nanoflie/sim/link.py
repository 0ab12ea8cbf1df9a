"""The Crazyradio link: setpoint latency, packet loss and a throughput cap (thesis Table 7.2).

One-way delay is 6.4 +/- 2.2 ms at 1400 B/s down and 1500 B/s up; past about 5,900 B/s of
downlink the radio queues and the delay rises towards 38 ms. Packets keep their order.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from nanoflie.config import bounded

T = TypeVar("T")


@dataclass(frozen=True)
class LinkOptions:
    latency_mean_s: float = bounded(0.0064, 0.0, 1.0)
    latency_std_s: float = bounded(0.0022, 0.0, 1.0)
    latency_min_s: float = bounded(0.001, 0.0, 1.0)
    loss: float = bounded(0.0, 0.0, 1.0, "probability a packet is lost")
    throughput_cap_b_s: float = bounded(5900.0, 100.0, 1e6, "downlink bytes/s before queueing")
    congested_latency_s: float = bounded(0.038, 0.0, 1.0)
    packet_overhead_b: int = bounded(2, 0, 64, "header + ack bytes per packet")


class DelayLine(Generic[T]):
    """An ordered queue with random per-item delay and loss."""

    def __init__(self, opts: LinkOptions, rng: np.random.Generator):
        self.opts = opts
        self.rng = rng
        self._q: deque[tuple[float, T]] = deque()
        self._last_arrival = -1.0
        self.extra_latency_s = 0.0
        self.sent = 0
        self.lost = 0
        self._noise = np.empty(0)
        self._u = np.empty(0)
        self._i = 0

    def _draw(self) -> tuple[float, float]:
        if self._i >= len(self._noise):
            self._noise = self.rng.standard_normal(2048)
            self._u = self.rng.random(2048)
            self._i = 0
        i = self._i
        self._i += 1
        return float(self._noise[i]), float(self._u[i])

    def push(self, t: float, item: T) -> None:
        o = self.opts
        n, u = self._draw()
        self.sent += 1
        if u < o.loss:
            self.lost += 1
            return
        delay = max(o.latency_min_s, o.latency_mean_s + o.latency_std_s * n) + self.extra_latency_s
        arrival = max(t + delay, self._last_arrival)
        self._last_arrival = arrival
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
