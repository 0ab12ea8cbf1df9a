"""The downlink capacity model: a bounded radio link in front of the socket.

The thesis measured the Crazyflie radio at about 6.4 ms one-way delay up to about
5,900 B/s down, and 38 ms above (Table 7.2, docs/facts.md "Radio link"): past it, packets queue.
A token bucket holds at most ``burst_B`` bytes and never goes below zero: a packet leaves
when the bucket holds its bytes, or, while the link is busy, when the packets ahead of it
have left at ``capacity_B_s``. Departure times are fixed at submission, so packets leave in
FIFO order and the queueing delay grows with the excess.

The queue is bounded as the radio's is. Each client address has a fixed number of slots per
traffic class (link control, replies, log data), and only ``max_clients`` addresses may have
packets queued at once; a packet without a slot is dropped and counted. So a reply flood
cannot grow memory or push the link's delay past ``queue_depth`` packets, and the link
control replies (cflib's echo) keep their own slots and are never crowded out by TOC
replies; when those are full too, the newest echo takes the place of the oldest queued one.
A reply that would wait longer than ``max_reply_delay_s`` is dropped as well, which bounds
the backlog of many clients together. Log data are dropped sooner: in ``drop`` mode when
the bucket cannot send them at once, in ``delay`` mode when they would wait longer than
``max_queue_delay_s``.
``off`` sends everything at once and only counts: it has no slots, and stays bounded only
because the peer's loop drains it after every batch (keep ``latency_s`` 0 there).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
from typing import Literal

from nanoflie.core.config import bounded

Address = tuple[str, int]
TrafficClass = Literal["control", "reply", "log"]
_CLASSES: tuple[TrafficClass, ...] = ("control", "reply", "log")


@dataclass(frozen=True)
class LinkOptions:
    mode: Literal["delay", "drop", "off"] = "delay"
    capacity_B_s: float = bounded(5900.0, 100.0, 1e8, "downlink capacity, bytes per second")
    burst_B: float = bounded(1024.0, 31.0, 1e8, "bucket size: bytes sent at once after idling")
    max_queue_delay_s: float = bounded(0.5, 0.0, 10.0, "longer queueing drops a log packet")
    max_reply_delay_s: float = bounded(0.75, 0.0, 10.0, "longer queueing drops a reply")
    latency_s: float = bounded(0.0, 0.0, 1.0, "fixed one-way delay added to every packet")
    queue_depth: int = bounded(64, 1, 4096, "queued replies (and log packets) per client")
    control_depth: int = bounded(8, 1, 256, "queued link-control replies (echo) per client")
    max_clients: int = bounded(16, 1, 1024, "addresses that may have packets queued at once")


@dataclass(frozen=True, slots=True)
class LinkStats:
    bytes_submitted: int
    bytes_sent: int
    packets_sent: int
    packets_delayed: int
    packets_dropped: int  # all classes
    max_queue_delay_s: float
    queued: int
    rate_B_s: float  # bytes sent over the last completed one-second window
    replies_dropped: int = 0  # control and reply packets dropped for want of a slot
    log_dropped: int = 0
    max_queued: int = 0  # the high-water mark of ``queued``
    clients_queued: int = 0  # addresses with packets queued now


class LinkShaper:
    """Bounded FIFO of outgoing datagrams released by a token bucket. The peer's loop owns it."""

    def __init__(self, options: LinkOptions, now: float):
        self.options = options
        self._tokens = options.burst_B  # always within [0, burst_B]
        self._last = now  # the bucket's level is known at this time
        self._free_at = now  # the link is busy with queued packets until then
        # [leaves at, address, datagram, class, submitted at]: lists, so that a full
        # control queue can put a fresh echo into its oldest entry
        self._queue: deque[list] = deque()
        self._control: dict[Address, deque[list]] = {}
        self._slots: Counter[tuple[Address, TrafficClass]] = Counter()
        self._per_client: Counter[Address] = Counter()
        self._submitted = 0
        self._sent_bytes = 0
        self._sent_packets = 0
        self._delayed = 0
        self._dropped: Counter[TrafficClass] = Counter()
        self._max_delay = 0.0
        self._max_queued = 0
        self._window_start = now
        self._window_bytes = 0
        self._rate = 0.0

    @property
    def tokens(self) -> float:
        return self._tokens

    def _depth(self, kind: TrafficClass) -> int:
        return self.options.control_depth if kind == "control" else self.options.queue_depth

    def _has_slot(self, addr: Address, kind: TrafficClass) -> bool:
        if self._slots[(addr, kind)] >= self._depth(kind):
            return False
        return addr in self._per_client or len(self._per_client) < self.options.max_clients

    def _departure(self, n: int, now: float) -> float:
        """When ``n`` bytes submitted at ``now`` would leave, without committing them."""
        opts = self.options
        if now < self._free_at:  # busy: after the packets ahead, at the link's rate
            return self._free_at + n / opts.capacity_B_s
        tokens = min(opts.burst_B, self._tokens + max(0.0, now - self._last) * opts.capacity_B_s)
        return now if tokens >= n else now + (n - tokens) / opts.capacity_B_s

    def _commit(self, n: int, now: float, leave: float) -> None:
        opts = self.options
        if leave <= now and now >= self._free_at:
            refill = max(0.0, now - self._last) * opts.capacity_B_s
            self._tokens = max(0.0, min(opts.burst_B, self._tokens + refill) - n)
            self._last = max(self._last, now)
        else:  # the bucket is empty when the packet leaves; it refills from then on
            self._tokens = 0.0
            self._last = self._free_at = leave

    def submit(
        self,
        addr: Address,
        data: bytes,
        now: float,
        droppable: bool = True,
        kind: TrafficClass | None = None,
    ) -> bool:
        """Queue ``data`` for ``addr``. False if the model dropped it (and counted it).

        ``kind`` defaults to ``"log"`` for a droppable packet and ``"reply"`` otherwise.
        Replies are dropped only when their client has no slot left (a flood); log data
        also by time, as the firmware drops log packets when its queue is full.
        """
        kind = kind or ("log" if droppable else "reply")
        n = len(data)
        self._submitted += n
        opts = self.options
        if opts.mode != "off" and not self._has_slot(addr, kind):
            self._dropped[kind] += 1
            return kind == "control" and self._replace_oldest_control(addr, data, now)
        leave = now
        if opts.mode != "off":
            leave = self._departure(n, now)
            wait = leave - now
            if kind == "log":
                too_late = wait > 0.0 and (opts.mode == "drop" or wait > opts.max_queue_delay_s)
            else:
                too_late = wait > opts.max_reply_delay_s
            if too_late:
                self._dropped[kind] += 1
                return kind == "control" and self._replace_oldest_control(addr, data, now)
            self._commit(n, now, leave)
        entry = [leave + opts.latency_s, addr, data, kind, now]
        self._queue.append(entry)
        if kind == "control":
            self._control.setdefault(addr, deque()).append(entry)
        self._slots[(addr, kind)] += 1
        self._per_client[addr] += 1
        self._max_queued = max(self._max_queued, len(self._queue))
        return True

    def _replace_oldest_control(self, addr: Address, data: bytes, now: float) -> bool:
        """A full control queue keeps the newest: the next control packet to leave for
        ``addr`` carries ``data`` instead (its old content counts as dropped), so a
        client's fresh echo is answered first after an echo flood."""
        queued = self._control.get(addr)
        if not queued:
            return False
        oldest = queued[0]
        oldest[2], oldest[4] = data, now
        return True

    def next_ready(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def _release(self, addr: Address, kind: TrafficClass) -> None:
        for counter, key in ((self._slots, (addr, kind)), (self._per_client, addr)):
            counter[key] -= 1
            if counter[key] <= 0:
                del counter[key]

    def pop_ready(self, now: float) -> list[tuple[Address, bytes]]:
        out = []
        latency = self.options.latency_s
        while self._queue and self._queue[0][0] <= now:
            leave, addr, data, kind, submitted = self._queue.popleft()
            self._release(addr, kind)
            if kind == "control":
                self._pop_control(addr)
            out.append((addr, data))
            wait = leave - latency - submitted
            if wait > 1e-12:
                self._delayed += 1
                self._max_delay = max(self._max_delay, wait)
            self._sent_bytes += len(data)
            self._sent_packets += 1
            self._window_bytes += len(data)
        if now - self._window_start >= 1.0:
            self._rate = self._window_bytes / (now - self._window_start)
            self._window_start = now
            self._window_bytes = 0
        return out

    def _pop_control(self, addr: Address) -> None:
        queued = self._control[addr]
        queued.popleft()
        if not queued:
            del self._control[addr]

    def clear(self) -> None:
        self._queue.clear()
        self._control.clear()
        self._slots.clear()
        self._per_client.clear()

    def stats(self) -> LinkStats:
        replies = self._dropped["control"] + self._dropped["reply"]
        return LinkStats(
            self._submitted,
            self._sent_bytes,
            self._sent_packets,
            self._delayed,
            replies + self._dropped["log"],
            self._max_delay,
            len(self._queue),
            self._rate,
            replies_dropped=replies,
            log_dropped=self._dropped["log"],
            max_queued=self._max_queued,
            clients_queued=len(self._per_client),
        )
