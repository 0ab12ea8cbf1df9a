"""Relating the Crazyflie's clock to the host clock (thesis sec. 6.4, fig. 6.4).

The thesis firmware answered a special ping with its own time stamp. The stock firmware and
cflib have no such ping, so the same estimate is split over two things the stock link does have:

- **Round trip**: the LINKCTRL echo channel (port 15, channel 0) sends any payload back
  unchanged. The host sends its own time and reads the round trip ``rtt = t_pong - t_ping``
  when it returns; assuming symmetric up- and downlink, the one-way delay is ``rtt / 2``.
- **Device time**: every log packet carries the firmware's uptime in ms (24 bits) at the
  moment the log timer fired. A packet received at host time ``t_rx`` with stamp ``fw`` gives
  ``t_rx - fw = offset + downlink delay``. Its minimum over a sliding window is the offset
  plus the least downlink delay, which the symmetric assumption puts at ``min rtt / 2``.

So ``host_time(fw) = fw + min_window(t_rx - fw) - min_window(rtt) / 2``. The windows let
the estimate follow clock drift (crystal ppm) and a changed link.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from nanoflie.core.config import bounded

STAMP_BITS = 24
STAMP_MODULUS_MS = 1 << STAMP_BITS


class SlidingMinimum:
    """The minimum of the values added over the last ``window_s`` seconds (monotonic deque)."""

    def __init__(self, window_s: float):
        self.window_s = window_s
        self._q: deque[tuple[float, float]] = deque()

    def add(self, t: float, value: float) -> None:
        q = self._q
        while q and q[-1][1] >= value:
            q.pop()
        q.append((t, value))
        while q and q[0][0] < t - self.window_s:
            q.popleft()

    @property
    def value(self) -> float | None:
        return self._q[0][1] if self._q else None


class StampUnwrapper:
    """Unwraps the firmware's 24-bit millisecond log stamps (they wrap every 4.66 h)."""

    def __init__(self) -> None:
        self._last: int | None = None
        self._base = 0

    def __call__(self, stamp_ms: int) -> int:
        stamp_ms &= STAMP_MODULUS_MS - 1
        if self._last is not None and stamp_ms < self._last - STAMP_MODULUS_MS // 2:
            self._base += STAMP_MODULUS_MS
        elif self._last is not None and stamp_ms > self._last + STAMP_MODULUS_MS // 2:
            return self._base - STAMP_MODULUS_MS + stamp_ms  # a late packet from before a wrap
        self._last = stamp_ms
        return self._base + stamp_ms


@dataclass(frozen=True)
class ClockSyncOptions:
    window_s: float = bounded(10.0, 0.1, 3600.0, "sliding window of both minima")


@dataclass(frozen=True, slots=True)
class ClockEstimate:
    offset_s: float | None  # host time minus device time
    rtt_s: float | None  # least round trip in the window
    one_way_s: float | None  # rtt / 2
    pings: int
    stamps: int


class ClockSync:
    """Host-time stamps for the firmware's log stamps; feed it pings and log packets."""

    def __init__(self, options: ClockSyncOptions | None = None):
        self.options = options or ClockSyncOptions()
        self._rtt = SlidingMinimum(self.options.window_s)
        self._raw = SlidingMinimum(self.options.window_s)
        self._unwrap = StampUnwrapper()
        self.pings = 0
        self.stamps = 0
        self.last_rtt_s: float | None = None

    def add_ping(self, t_send: float, t_receive: float) -> None:
        rtt = t_receive - t_send
        if rtt < 0.0:
            return
        self._rtt.add(t_receive, rtt)
        self.last_rtt_s = rtt
        self.pings += 1

    def add_stamp(self, stamp_ms: int, t_receive: float) -> float:
        """Record a log packet; returns its device time in seconds (unwrapped)."""
        fw_s = self._unwrap(stamp_ms) / 1000.0
        self._raw.add(t_receive, t_receive - fw_s)
        self.stamps += 1
        return fw_s

    def estimate(self) -> ClockEstimate:
        rtt = self._rtt.value
        raw = self._raw.value
        one_way = None if rtt is None else rtt / 2.0
        offset = None if raw is None else raw - (one_way or 0.0)
        return ClockEstimate(offset, rtt, one_way, self.pings, self.stamps)

    def host_time(self, device_s: float) -> float:
        """Host time of a device time; before any log packet, raises ValueError."""
        est = self.estimate()
        if est.offset_s is None:
            raise ValueError("no log packet seen yet: the clock offset is unknown")
        return device_s + est.offset_s

    def stamp(self, stamp_ms: int, t_receive: float) -> float:
        """:meth:`add_stamp` then :meth:`host_time`: the host time a log sample was taken."""
        return self.host_time(self.add_stamp(stamp_ms, t_receive))
