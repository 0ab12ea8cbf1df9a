"""The firmware's stabilizer data types (``stabilizer_types.h``) as small mutable classes.

Units and frames are the firmware's: metres, m/s, degrees for attitude (``State`` uses the
legacy CF2 frame, in which pitch is inverted), deg/s for rates, accelerations in g for
sensors. World frame: x forward, y left, z up. Only plain floats and ints, so the C reference
vectors compare field by field.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum


class StabMode(IntEnum):
    """``stab_mode_t``."""

    DISABLE = 0
    ABS = 1
    VELOCITY = 2


@dataclass
class Vec3:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)


@dataclass
class Attitude:
    """``attitude_t``: roll, pitch, yaw in degrees (or deg/s as a rate)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0


@dataclass
class Quaternion:
    """``quaternion_t``: x, y, z, w (the firmware's order)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


@dataclass
class SetpointMode:
    """``setpoint_mode_t``: one :class:`StabMode` per axis."""

    x: StabMode = StabMode.DISABLE
    y: StabMode = StabMode.DISABLE
    z: StabMode = StabMode.DISABLE
    roll: StabMode = StabMode.DISABLE
    pitch: StabMode = StabMode.DISABLE
    yaw: StabMode = StabMode.DISABLE
    quat: StabMode = StabMode.DISABLE


@dataclass
class Setpoint:
    """``setpoint_t``. ``timestamp`` in ms of firmware uptime."""

    timestamp: int = 0
    attitude: Attitude = field(default_factory=Attitude)
    attitude_rate: Attitude = field(default_factory=Attitude)
    attitude_quaternion: Quaternion = field(default_factory=Quaternion)
    thrust: float = 0.0
    position: Vec3 = field(default_factory=Vec3)
    velocity: Vec3 = field(default_factory=Vec3)
    acceleration: Vec3 = field(default_factory=Vec3)
    jerk: Vec3 = field(default_factory=Vec3)
    velocity_body: bool = False
    mode: SetpointMode = field(default_factory=SetpointMode)


@dataclass
class State:
    """``state_t``: attitude in deg (legacy CF2 frame: pitch inverted), position m,
    velocity m/s, acc in g without gravity on z."""

    attitude: Attitude = field(default_factory=Attitude)
    attitude_quaternion: Quaternion = field(default_factory=Quaternion)
    position: Vec3 = field(default_factory=Vec3)
    velocity: Vec3 = field(default_factory=Vec3)
    acc: Vec3 = field(default_factory=Vec3)


@dataclass
class SensorData:
    """``sensorData_t``: acc in g, gyro in deg/s (body frame), baro asl in m."""

    acc: Vec3 = field(default_factory=Vec3)
    gyro: Vec3 = field(default_factory=Vec3)
    baro_asl: float = 0.0
    baro_pressure: float = 0.0
    baro_temperature: float = 0.0


@dataclass
class Control:
    """``control_t`` in ``controlModeLegacy``: int16 roll, pitch, yaw and a float thrust."""

    roll: int = 0
    pitch: int = 0
    yaw: int = 0
    thrust: float = 0.0


@dataclass
class TrajPoint:
    """``struct traj_eval``: the planner's goal at a time."""

    pos: Vec3 = field(default_factory=Vec3)
    vel: Vec3 = field(default_factory=Vec3)
    acc: Vec3 = field(default_factory=Vec3)
    omega: Vec3 = field(default_factory=Vec3)
    yaw: float = 0.0  # rad
    jerk: Vec3 = field(default_factory=Vec3)  # m/s^3 (the HL commander copies it)


@dataclass(frozen=True)
class FirmwareVariable:
    """One log or param variable the firmware declares (``LOG_ADD`` / ``PARAM_ADD``).

    ``set`` is None for a log variable or a read-only param. ``lo``/``hi`` bound a param
    write (the CRTP layer refuses others, as the firmware's range checks do).
    """

    name: str  # "group.name"
    ctype: str  # "float", "uint8_t", ... (nanoflie.crtp.toc.CTYPES)
    get: Callable[[], float]
    set: Callable[[float], None] | None = None
    lo: float = float("-inf")
    hi: float = float("inf")
    persistent: bool = False
