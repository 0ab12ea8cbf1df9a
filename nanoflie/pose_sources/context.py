"""What the flight loop hands its scheduled participants: the context, a source, an observer.

The loop schedules one :class:`FlightSource` (it turns the simulation, or a real vehicle's
streams, into the poses the position controller sees) and any number of
:class:`FlightObserver` objects (a dataset recorder, the rerun logger), which watch the
flight and may render sensors on their own schedule, but never change it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from nanoflie.core.messages import PoseEstimate, Setpoint
from nanoflie.core.rng import RandomStreams
from nanoflie.pose_sources.truth_log import TruthFn

if TYPE_CHECKING:
    from nanoflie.scenario import Scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World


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
