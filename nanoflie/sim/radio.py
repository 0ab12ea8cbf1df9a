"""The simulated Crazyradio link: setpoints up, scheduled telemetry down.

:class:`Radio` holds the two :class:`~nanoflie.sim.link.DelayLine` queues (latency, jitter and
loss) and the telemetry schedule: each enabled kind (attitude, IMU, barometer, battery) is
sampled at its rate from the vehicle and pushed on the downlink. The bytes per second the
schedule puts on the air set the link load, and so the latency, of both directions.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from nanoflie.core.messages import Setpoint
from nanoflie.core.rng import RandomStreams
from nanoflie.sim.link import DelayLine
from nanoflie.sim.options import LinkOptions, TelemetryOptions

#: Payload bytes of one telemetry message of each kind (a 4-byte timestamp and the values).
TELEMETRY_BYTES: dict[str, int] = {
    "attitude": 4 + 12,
    "imu": 4 + 24,
    "baro": 4 + 12,
    "battery": 4 + 6,
}

TelemetrySource = Callable[[float], object | None]

#: The telemetry kinds, in the order a tick samples them (the rows of ``Radio.schedule``).
TELEMETRY_KINDS = ("attitude", "imu", "baro", "battery")




class Radio:
    """Uplink and downlink; :meth:`telemetry_tick` samples the telemetry that is due.

    ``sources`` maps each telemetry kind to a function of the time that returns its message
    (or None when there is nothing to send, e.g. a barometer that is off).
    """

    def __init__(
        self,
        telemetry: TelemetryOptions,
        link: LinkOptions,
        rngs: RandomStreams,
        sources: Mapping[str, TelemetrySource],
    ):
        self.link_options = link
        self.uplink: DelayLine[Setpoint] = DelayLine(link, rngs.uplink)
        self.downlink: DelayLine[object] = DelayLine(link, rngs.downlink)
        self._sources = dict(sources)
        # One row per kind of TELEMETRY_KINDS: next sample time, period, enabled (0/1); a
        # float array, so that a compiled loop (nanoflie.sim.fast_step) can keep the schedule.
        self.schedule = np.zeros((len(TELEMETRY_KINDS), 3))
        rates = (telemetry.attitude_hz, telemetry.imu_hz, telemetry.baro_hz, telemetry.battery_hz)
        for row, hz in zip(self.schedule, rates, strict=True):
            if hz > 0:
                row[:] = 0.0, 1.0 / hz, 1.0
        self.downlink_bytes_s = self._downlink_load()
        self.downlink.set_downlink_load(self.downlink_bytes_s)
        self.uplink.set_downlink_load(self.downlink_bytes_s)

    def _downlink_load(self) -> float:
        """Bytes per second the configured telemetry puts on the radio."""
        total = 0.0
        for name, (_, period, on) in zip(TELEMETRY_KINDS, self.schedule.tolist(), strict=True):
            if on:
                total += (TELEMETRY_BYTES[name] + self.link_options.packet_overhead_b) / period
        return total

    def due(self, name: str) -> bool:
        """Whether telemetry kind ``name`` is scheduled."""
        return bool(self.schedule[TELEMETRY_KINDS.index(name), 2])

    def send(self, t: float, setpoint: Setpoint) -> None:
        """A setpoint sent from the host at ``t``."""
        self.uplink.push(t, setpoint)

    def received(self, t: float) -> list[object]:
        """Telemetry that reached the host by ``t``, oldest first."""
        return self.downlink.pop_ready(t)

    def stop_telemetry(self) -> None:
        """Send no more telemetry (for hosts that read the vehicle's state directly).

        The link load of the configured telemetry, and so the latency, stays as configured.
        """
        self.schedule[:, 2] = 0.0

    def telemetry_tick(self, t: float) -> None:
        """Sample and push every telemetry kind that is due at ``t``."""
        sched = self.schedule
        for i, (t_next, period, on) in enumerate(sched.tolist()):
            if not on or t < t_next:
                continue
            sched[i, 0] = t_next + period
            msg = self._sources[TELEMETRY_KINDS[i]](t)
            if msg is not None:
                self.downlink.push(t, msg)
