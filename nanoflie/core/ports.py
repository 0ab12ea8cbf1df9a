"""The one seam: small protocols that the simulator and the hardware both implement."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, runtime_checkable

from nanoflie.core.messages import (
    Attitude,
    Baro,
    Battery,
    CameraFrame,
    DepthFrame,
    Goal,
    ImuSample,
    PoseEstimate,
    Setpoint,
)

Telemetry = Attitude | ImuSample | Baro | Battery


@runtime_checkable
class Vehicle(Protocol):
    """A Crazyflie, simulated or real."""

    def send_setpoint(self, setpoint: Setpoint) -> None: ...

    def telemetry(self) -> Iterable[Telemetry]:
        """Telemetry that arrived since the last call, oldest first."""
        ...


@runtime_checkable
class FrameSource(Protocol):
    def frames(self) -> Iterable[CameraFrame]: ...


@runtime_checkable
class DepthSource(Protocol):
    def depth_frames(self) -> Iterable[DepthFrame]: ...


@runtime_checkable
class PoseSource(Protocol):
    def poses(self) -> Iterable[PoseEstimate]:
        """Poses that arrived since the last call, oldest first."""
        ...


@runtime_checkable
class PoseEstimator(Protocol):
    name: str

    def feed(self, message: object) -> list[PoseEstimate]: ...


@runtime_checkable
class PositionController(Protocol):
    def reset(self) -> None: ...

    def update(self, pose: PoseEstimate, goal: Goal) -> Setpoint: ...


@runtime_checkable
class SensorStream(Protocol):
    """One sensor's messages as the host receives them, simulated or from hardware.

    A simulated stream renders on the sim clock: ``next_event_t`` is the flight time of its next
    capture or arrival, and the loop steps the physics to it. A hardware stream is polled:
    ``next_event_t`` is ``inf`` and ``poll`` returns what arrived since the last call. Times in
    the messages are flight times (seconds since the flight's origin) in both cases.
    """

    name: str

    def next_event_t(self) -> float: ...

    def poll(self, t: float) -> list[object]:
        """Messages (CameraFrame, DepthFrame, Baro, ...) received by flight time ``t``."""
        ...

    def close(self) -> None: ...
