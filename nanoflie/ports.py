"""The one seam: small protocols that the simulator and the hardware both implement."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, runtime_checkable

from nanoflie.messages import (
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
