"""The sensor streams a pose source is assembled from (simulated or from hardware adapters).

A pose source is a sensor stream plus an estimator: :class:`SourceStreams` names the streams a
source may read, each a :class:`~nanoflie.core.ports.SensorStream`:

========== ================================= ================================================
field       messages                          used by
========== ================================= ================================================
mocap       :class:`PoseEstimate` (``mocap``) ``mocap``, ``truth``, the Kinect with
                                              ``control: truth``, the VI-SLAM with
                                              ``control_from: mocap`` or ``bootstrap: mocap``
frames      :class:`CameraFrame` (PAL camera) ``vislam``
depth       :class:`DepthFrame` (Kinect)      ``kinect``
ground_baro :class:`Baro` (base station)      ``vislam`` with ``reference_baro`` (optional)
========== ================================= ================================================

Every factory in :data:`nanoflie.pose_sources.SOURCES` takes ``(ctx, streams=None)``; ``None``
means :func:`sim_streams`, the simulated streams that render or sample ``ctx.world``. A
hardware flight passes its adapters instead (``ctx.world`` is then None). The source owns the
streams it is given: its ``close()`` closes them.

``ground_baro`` is polled with the time of each vehicle barometer reading that reaches the host
(:meth:`~nanoflie.pose_sources.context.FlightSource.feed_telemetry`); the simulated one returns the
reference's reading current at that time, a hardware one what arrived since the last call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.errors import ScenarioError
from nanoflie.core.ports import SensorStream

if TYPE_CHECKING:
    from nanoflie.pose_sources.context import FlightContext

__all__ = ["SourceStreams", "require_stream", "world_gravity"]


@dataclass
class SourceStreams:
    """The sensor streams of one flight; a source reads the ones its kind needs."""

    mocap: SensorStream | None = None
    frames: SensorStream | None = None
    depth: SensorStream | None = None
    ground_baro: SensorStream | None = None

    def close(self) -> None:
        for s in (self.mocap, self.frames, self.depth, self.ground_baro):
            if s is not None:
                s.close()


def require_stream(streams: SourceStreams, name: str, kind: str, why: str) -> SensorStream:
    """``streams.<name>``, or a :class:`ScenarioError` that says which stream is missing."""
    stream = getattr(streams, name)
    if stream is None:
        raise ScenarioError(
            f"the {kind!r} pose source needs a {name!r} sensor stream ({why}); pass "
            f"SourceStreams({name}=...) or fly in simulation",
            key="pose_source.kind",
        )
    return stream


def world_gravity(ctx: FlightContext) -> float:
    """The gravity the estimators remove: the simulated world's, else the standard value."""
    if ctx.world is None:
        return GRAVITY_M_S2
    return -float(ctx.world.model.opt.gravity[2])
