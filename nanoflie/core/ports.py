"""The one seam: small protocols that the simulator and the hardware both implement."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol, runtime_checkable

import numpy as np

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


# The flight loop's seams (nanoflie.flight.loop): the simulator and a real vehicle each
# implement them; the sources and links are checked against them by mypy (make lint).

# One ground-truth row: (t, p_BinW, q_WtoB_wxyz).
TruthRow = tuple[float, np.ndarray, np.ndarray]


class Clock(Protocol):
    def now(self) -> float:
        """Flight time, seconds."""
        ...

    def wait_until(self, t_next: float) -> None:
        """Let time pass up to ``t_next`` (at least one step on the sim clock)."""
        ...


class VehicleLink(Protocol):
    telemetry_period_s: float  # 0: drain on every pass

    def send(self, setpoint: Setpoint, t: float) -> None: ...

    def telemetry(self, t: float) -> list[object]:
        """Telemetry received by flight time ``t``, in flight time, oldest first."""
        ...

    def status(self) -> tuple[float, float | None, Any]:
        """(thrust fraction 0..1, battery voltage or None before the first report, motor PWM
        or None) for the log."""
        ...


class TruthFeed(Protocol):
    def next_event_t(self) -> float: ...

    def rows(self, t: float) -> list[TruthRow]:
        """Ground-truth rows due by ``t``, oldest first."""
        ...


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
