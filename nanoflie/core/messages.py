"""Messages exchanged between the ports.

Every message is a frozen, slotted dataclass with a timestamp in seconds, SI units and
frame-explicit names. Degrees and the uint16 thrust appear only in :class:`Setpoint`,
exactly as the Crazyflie commander takes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class ImuSample:
    t: float
    gyro_B_rad_s: np.ndarray  # (3,)
    acc_B_m_s2: np.ndarray  # (3,) specific force, +g on z at rest


@dataclass(frozen=True, slots=True)
class Attitude:
    """Onboard attitude estimate, as the firmware logs it (stabilizer.roll/pitch/yaw)."""

    t: float
    q_WtoB_wxyz: np.ndarray  # (4,) rotation of the body frame expressed in the world frame
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True, slots=True)
class Baro:
    t: float
    pressure_pa: float
    temperature_c: float
    asl_m: float


@dataclass(frozen=True, slots=True)
class Battery:
    t: float
    vbat_v: float
    state_of_charge: float  # 0..1
    current_a: float


@dataclass(frozen=True, slots=True)
class MotorOutput:
    t: float
    pwm: tuple[int, int, int, int]  # motor.m1..m4, 0..65535


@dataclass(frozen=True, slots=True)
class CameraFrame:
    t_capture: float
    t_receive: float
    image: np.ndarray  # (H, W) uint8 or (H, W, 3) uint8
    interlaced: bool = True
    seq: int = 0
    corrupt: bool = False  # ground truth, known only in simulation


@dataclass(frozen=True, slots=True)
class DepthFrame:
    t_capture: float
    t_receive: float
    depth_m: np.ndarray  # (H, W) float32, NaN where invalid (REP 118)
    seq: int = 0


@dataclass(frozen=True, slots=True)
class PoseEstimate:
    t: float  # time the pose refers to (measurement time), not arrival time
    p_BinW: np.ndarray  # (3,)
    q_WtoB_wxyz: np.ndarray  # (4,)
    source: str
    valid: bool = True
    t_receive: float | None = None


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A commander setpoint, as cflib's ``commander.send_setpoint(roll, pitch, yawrate, thrust)``.

    +roll is right side down, +pitch is nose down (fly forward), +yawrate turns clockwise seen
    from above, thrust is 0..65535 (values under 1000 read as 0; capped at 60000 onboard).
    """

    t: float
    roll_deg: float
    pitch_deg: float
    yawrate_deg_s: float
    thrust: int


@dataclass(frozen=True, slots=True)
class Goal:
    p_BinW: np.ndarray  # (3,)
    yaw_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class ControllerTerms:
    """P, I and D contributions of one position-control step, published for tuning."""

    t: float
    p: dict[str, float] = field(default_factory=dict)
    i: dict[str, float] = field(default_factory=dict)
    d: dict[str, float] = field(default_factory=dict)
