"""Pose sources and observers that the flight loop schedules on the sim clock.

The flight loop knows two kinds of scheduled participants
(:mod:`~nanoflie.pose_sources.context`): one ``FlightSource``, which turns the simulation into
the poses the position controller sees (motion capture, the Kinect tracker, the VI-SLAM), and
any number of ``FlightObserver`` objects (a dataset recorder, the rerun logger). Both expose
``next_event_t()`` and ``advance(t)``; the loop steps the physics to the earliest event of all of
them. A source is built from a :class:`~nanoflie.pose_sources.context.FlightContext` by the factory
named in :data:`SOURCES` for the scenario's ``pose_source.kind``; a source class may define a
``prepare_mjcf(scenario, mjcf_root)`` classmethod to add bodies or cameras before the world is
compiled (the Kinect does).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from nanoflie.core.ports import FlightSource










# kind -> "module:factory"; a factory takes ``(ctx: FlightContext, streams: SourceStreams | None
# = None)`` and returns a FlightSource; ``None`` builds the simulated streams from ctx.world
# (nanoflie.pose_sources.sim_streams.sim_streams), a hardware flight passes its own.
SOURCES: dict[str, str] = {
    "mocap": "nanoflie.pose_sources.mocap:MocapFlightSource",
    "truth": "nanoflie.pose_sources.mocap:truth_source",
    "kinect": "nanoflie.pose_sources.kinect:KinectFlightSource",
    "vislam": "nanoflie.pose_sources.vislam:VislamFlightSource",
}


def source_factory(kind: str) -> Callable[..., FlightSource]:
    from nanoflie.core.errors import ScenarioError

    target = SOURCES.get(kind)
    if target is None:
        raise ScenarioError(
            f"unknown pose source {kind!r}; allowed: {', '.join(SOURCES)}", key="pose_source.kind"
        )
    module, _, attr = target.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError(
            f"pose source {kind!r} is not available in this version ({exc})",
            key="pose_source.kind",
        ) from exc
    return factory
