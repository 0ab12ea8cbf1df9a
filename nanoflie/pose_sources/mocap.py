"""Motion capture (or the exact truth) as the flight's pose source."""

from __future__ import annotations

from typing import Any

from nanoflie.core.messages import PoseEstimate
from nanoflie.pose_sources.context import FlightContext
from nanoflie.pose_sources.sim_streams import sim_streams
from nanoflie.pose_sources.streams import SourceStreams, require_stream


class MocapFlightSource:
    """The poses of the mocap stream as a flight source (``ideal=True``: the true pose).

    ``streams.mocap`` yields :class:`PoseEstimate` messages; without ``streams`` it is the
    simulated motion capture of ``pose_source.mocap`` (ideal: exact and unlagged, at 100 Hz).
    """

    def __init__(
        self, ctx: FlightContext, streams: SourceStreams | None = None, ideal: bool = False
    ) -> None:

        self.name = "truth" if ideal else "mocap"
        if streams is None:
            streams = sim_streams(ctx, self.name)
        self._stream = require_stream(streams, "mocap", self.name, "the poses it hands on")

    def next_event_t(self) -> float:
        return self._stream.next_event_t()

    def advance(self, t: float) -> list[PoseEstimate]:
        return self._stream.poll(t)  # type: ignore[return-value]

    def feed_telemetry(self, messages: list[object]) -> None:
        pass

    def diagnostics(self) -> dict[str, Any]:
        s = self._stream
        return {
            "dropped_samples": getattr(s, "dropped", None),
            "occluded_samples": getattr(s, "occluded", None),
        }

    def close(self) -> None:
        self._stream.close()


def truth_source(ctx: FlightContext, streams: SourceStreams | None = None) -> MocapFlightSource:
    return MocapFlightSource(ctx, streams, ideal=True)
