"""The downlink capacity model: a token bucket in front of the socket.

The thesis measured the Crazyflie radio at about 6.4 ms one-way delay up to about
5,900 B/s down, and 38 ms above (Table 7.2, docs/facts.md "Radio link"): past it, packets queue.
The bucket charges each datagram's bytes when it is submitted and lets the token count go
negative; a packet leaves when the count would be back at zero, so packets queue in FIFO
order and the queueing delay grows with the excess. In ``drop`` mode a packet without
tokens is dropped; in ``delay`` mode one that would wait longer than
``max_queue_delay_s`` is dropped; ``off`` only counts. Only log data are ever dropped (as
the firmware drops log packets when its queue is full); replies are only delayed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

from nanoflie.config import bounded

Address = tuple[str, int]


@dataclass(frozen=True)
class LinkOptions:
    mode: Literal["delay", "drop", "off"] = "delay"
    capacity_B_s: float = bounded(5900.0, 100.0, 1e8, "downlink capacity, bytes per second")
    burst_B: float = bounded(1024.0, 31.0, 1e8, "bucket size: bytes sent at once after idling")
    max_queue_delay_s: float = bounded(0.5, 0.0, 10.0, "longer queueing drops the packet")
    latency_s: float = bounded(0.0, 0.0, 1.0, "fixed one-way delay added to every packet")


@dataclass(frozen=True, slots=True)
class LinkStats:
    bytes_submitted: int
    bytes_sent: int
    packets_sent: int
    packets_delayed: int
    packets_dropped: int
    max_queue_delay_s: float
    queued: int
    rate_B_s: float  # bytes sent over the last completed one-second window


class LinkShaper:
    """FIFO of outgoing datagrams released by a token bucket. The peer's loop owns it."""

    def __init__(self, options: LinkOptions, now: float):
        self.options = options
        self._tokens = options.burst_B
        self._last = now
        self._queue: deque[tuple[float, Address, bytes]] = deque()
        self._submitted = 0
        self._sent_bytes = 0
        self._sent_packets = 0
        self._delayed = 0
        self._dropped = 0
        self._max_delay = 0.0
        self._window_start = now
        self._window_bytes = 0
        self._rate = 0.0

    def _refill(self, now: float) -> None:
        dt = max(0.0, now - self._last)
        self._last = max(self._last, now)
        self._tokens = min(self.options.burst_B, self._tokens + dt * self.options.capacity_B_s)

    def submit(self, addr: Address, data: bytes, now: float, droppable: bool = True) -> bool:
        """Queue ``data`` for ``addr``. False if the model dropped it.

        Replies to requests pass ``droppable=False``: they may wait but are never dropped,
        because cflib has no retries over UDP and would wait for them forever.
        """
        n = len(data)
        self._submitted += n
        opts = self.options
        wait = 0.0
        if opts.mode != "off":
            self._refill(now)
            after = self._tokens - n
            if after < 0.0:
                wait = -after / opts.capacity_B_s
                too_late = opts.mode == "drop" or wait > opts.max_queue_delay_s
                if too_late and droppable:
                    self._dropped += 1
                    return False
                self._delayed += 1
                self._max_delay = max(self._max_delay, wait)
            self._tokens = after
        self._queue.append((now + wait + opts.latency_s, addr, data))
        return True

    def next_ready(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def pop_ready(self, now: float) -> list[tuple[Address, bytes]]:
        out = []
        while self._queue and self._queue[0][0] <= now:
            _, addr, data = self._queue.popleft()
            out.append((addr, data))
            self._sent_bytes += len(data)
            self._sent_packets += 1
            self._window_bytes += len(data)
        if now - self._window_start >= 1.0:
            self._rate = self._window_bytes / (now - self._window_start)
            self._window_start = now
            self._window_bytes = 0
        return out

    def clear(self) -> None:
        self._queue.clear()

    def stats(self) -> LinkStats:
        return LinkStats(
            self._submitted,
            self._sent_bytes,
            self._sent_packets,
            self._delayed,
            self._dropped,
            self._max_delay,
            len(self._queue),
            self._rate,
        )
