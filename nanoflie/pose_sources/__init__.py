"""Pose sources and observers that the flight loop schedules on the sim clock.

The flight loop knows two kinds of scheduled participants:

* one :class:`FlightSource`, which turns the simulation into the poses the position controller
  sees (motion capture, the Kinect tracker, the VI-SLAM);
* any number of :class:`FlightObserver` objects (a dataset recorder, the rerun logger), which
  watch the flight and may render sensors on their own schedule, but never change it.

Both expose ``next_event_t()`` and ``advance(t)``; the loop steps the physics to the earliest
event of all of them. A source is built from a :class:`FlightContext` by the factory named in
:data:`SOURCES` for the scenario's ``pose_source.kind``; a source class may define a
``prepare_mjcf(scenario, mjcf_root)`` classmethod to add bodies or cameras before the world is
compiled (the Kinect does).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from nanoflie.core.messages import PoseEstimate, Setpoint
from nanoflie.core.rng import RandomStreams

if TYPE_CHECKING:
    from nanoflie.pose_sources.streams import SourceStreams
    from nanoflie.scenario import Scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

TruthFn = Callable[[], tuple[float, np.ndarray, np.ndarray]]


@dataclass
class FlightContext:
    """What a source or an observer may use: the scenario, the world, the vehicle, the rngs."""

    scenario: Scenario
    world: World
    vehicle: SimCrazyflie
    rngs: RandomStreams
    truth: TruthFn  # () -> (t, p_BinW, q_WtoB_wxyz), the true pose now
    observers: list[FlightObserver] = field(default_factory=list)

    def emit(self, kind: str, t: float, **payload: Any) -> None:
        """Hand a source's intermediate product (a frame, detections, timings) to observers."""
        for obs in self.observers:
            obs.on_event(kind, t, payload)


@runtime_checkable
class FlightSource(Protocol):
    name: str

    def next_event_t(self) -> float:
        """Sim time of the next thing this source must do (``inf`` when idle)."""
        ...

    def advance(self, t: float) -> list[PoseEstimate]:
        """Do what is due at ``t``; return the poses that arrive by ``t``, oldest first."""
        ...

    def feed_telemetry(self, messages: list[object]) -> None:
        """Onboard telemetry (attitude, IMU, baro, battery) that reached the host."""
        ...

    def diagnostics(self) -> dict[str, Any]:
        """Counts and timings for ``metrics.json`` (JSON-serialisable)."""
        ...

    def close(self) -> None: ...


class FlightObserver:
    """Watches a flight. Override what you need; every method is a no-op by default."""

    def start(self, ctx: FlightContext) -> None:
        pass

    def next_event_t(self) -> float:
        return float("inf")

    def advance(self, t: float) -> None:
        """Called when sim time reaches :meth:`next_event_t` (render, sample, ...)."""

    def on_tick(self, t: float, sample: dict[str, Any]) -> None:
        """The 100 Hz log: ``p_gt``, ``q_gt``, ``p_ref``, ``thrust_frac``, ``vbat``, ``pwm``."""

    def on_telemetry(self, message: object) -> None:
        pass

    def on_pose(self, pose: PoseEstimate) -> None:
        pass

    def on_setpoint(self, setpoint: Setpoint) -> None:
        pass

    def on_terms(self, terms: Any) -> None:
        """The position controller's P, I and D terms (:class:`ControllerTerms`)."""

    def on_event(self, kind: str, t: float, payload: dict[str, Any]) -> None:
        """Intermediate products emitted by the source through :meth:`FlightContext.emit`."""

    def finish(self, result: Any) -> None:
        """The flight ended; ``result`` is the :class:`FlightResult`."""


class MocapFlightSource:
    """The poses of the mocap stream as a flight source (``ideal=True``: the true pose).

    ``streams.mocap`` yields :class:`PoseEstimate` messages; without ``streams`` it is the
    simulated motion capture of ``pose_source.mocap`` (ideal: exact and unlagged, at 100 Hz).
    """

    def __init__(
        self, ctx: FlightContext, streams: SourceStreams | None = None, ideal: bool = False
    ) -> None:
        from nanoflie.pose_sources.streams import require_stream, sim_streams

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


def _truth_source(ctx: FlightContext, streams: SourceStreams | None = None) -> MocapFlightSource:
    return MocapFlightSource(ctx, streams, ideal=True)


# kind -> "module:factory"; a factory takes ``(ctx: FlightContext, streams: SourceStreams | None
# = None)`` and returns a FlightSource; ``None`` builds the simulated streams from ctx.world
# (nanoflie.pose_sources.streams.sim_streams), a hardware flight passes its own.
SOURCES: dict[str, str] = {
    "mocap": "nanoflie.pose_sources:MocapFlightSource",
    "truth": "nanoflie.pose_sources:_truth_source",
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
