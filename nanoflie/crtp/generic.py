"""The generic commander (CRTP port 7), decoded as ``crtp_commander_generic.c`` decodes it.

Channel 0 carries ``[type, data...]``. The firmware clears the setpoint (every mode
``DISABLE``, every value 0, the quaternion all zeros) and lets the type's decoder fill it in; a
type it has no decoder for leaves it cleared, and the cleared setpoint still goes to the
commander: it stops the motors. Arithmetic is in float32, as on the STM32. Where the
firmware asserts a length (a failed assert halts it) the peer refuses the packet instead and
counts it. Channel 1 carries meta commands; type 0 is notify-setpoint-stop, ``[0, u32
remain_valid_ms]``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nanoflie.firmware.cf2.types import Quaternion, Setpoint, StabMode

F32 = np.float32

# crtp_commander_generic.c, packetType_e
STOP, LEGACY_VELOCITY_WORLD, LEGACY_ZDISTANCE, CPPM_EMU, ALT_HOLD, LEGACY_HOVER = 0, 1, 2, 3, 4, 5
FULL_STATE, POSITION, VELOCITY_WORLD, ZDISTANCE, HOVER, MANUAL = 6, 7, 8, 9, 10, 11
META_NOTIFY_SETPOINTS_STOP = 0

# The cppm emulation's scales (the ``cppm`` params' defaults): deg, deg/s.
CPPM_ROLL_RATE, CPPM_PITCH_RATE, CPPM_ROLL_ANGLE, CPPM_PITCH_ANGLE, CPPM_YAW_RATE = (
    720.0, 720.0, 50.0, 50.0, 400.0)
MAX_AUX_RC_CHANNELS = 10
UINT16_MAX = 65535

_FOUR_F = struct.Struct("<ffff")
_FULL_STATE = struct.Struct("<hhhhhhhhhIhhh")
_MANUAL = struct.Struct("<fffHB")


class DecodeError(ValueError):
    """A generic setpoint the firmware would assert on: wrong length for its type."""


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded channel-0 packet: the setpoint, and whether its type was known."""

    setpoint: Setpoint
    known: bool


def cleared_setpoint() -> Setpoint:
    """``memset(setpoint, 0, sizeof(setpoint_t))``: the quaternion too is all zeros."""
    return Setpoint(attitude_quaternion=Quaternion(0.0, 0.0, 0.0, 0.0))


def f32(x: float) -> float:
    """``x`` rounded to float32, as a Python float."""
    return float(F32(x))


def _four(data: bytes, name: str) -> tuple[float, float, float, float]:
    if len(data) != _FOUR_F.size:
        raise DecodeError(f"{name} setpoint of {len(data)} data bytes, needs {_FOUR_F.size}")
    return _FOUR_F.unpack(data)


def _velocity(sp: Setpoint, data: bytes, yaw_sign: float) -> None:
    vx, vy, vz, yawrate = _four(data, "velocity world")
    sp.mode.x = sp.mode.y = sp.mode.z = StabMode.VELOCITY
    sp.velocity.x, sp.velocity.y, sp.velocity.z = vx, vy, vz
    sp.mode.yaw = StabMode.VELOCITY
    sp.attitude_rate.yaw = yaw_sign * yawrate


def _zdistance(sp: Setpoint, data: bytes, yaw_sign: float) -> None:
    roll, pitch, yawrate, z = _four(data, "z-distance")
    sp.mode.z = StabMode.ABS
    sp.position.z = z
    sp.mode.yaw = StabMode.VELOCITY
    sp.attitude_rate.yaw = yaw_sign * yawrate
    sp.mode.roll = sp.mode.pitch = StabMode.ABS
    sp.attitude.roll, sp.attitude.pitch = roll, pitch


def _hover(sp: Setpoint, data: bytes, yaw_sign: float) -> None:
    vx, vy, yawrate, z = _four(data, "hover")
    sp.mode.z = StabMode.ABS
    sp.position.z = z
    sp.mode.yaw = StabMode.VELOCITY
    sp.attitude_rate.yaw = yaw_sign * yawrate
    sp.mode.x = sp.mode.y = StabMode.VELOCITY
    sp.velocity.x, sp.velocity.y = vx, vy
    sp.velocity_body = True


def _alt_hold(sp: Setpoint, data: bytes) -> None:
    roll, pitch, yawrate, vz = _four(data, "altitude hold")
    sp.mode.z = StabMode.VELOCITY
    sp.velocity.z = vz
    sp.mode.yaw = StabMode.VELOCITY
    sp.attitude_rate.yaw = yawrate
    sp.mode.roll = sp.mode.pitch = StabMode.ABS
    sp.attitude.roll, sp.attitude.pitch = roll, pitch


def _position(sp: Setpoint, data: bytes) -> None:
    if len(data) < _FOUR_F.size:  # no assert in the firmware: it would read past the end
        raise DecodeError(f"position setpoint of {len(data)} data bytes, needs {_FOUR_F.size}")
    x, y, z, yaw = _FOUR_F.unpack_from(data)
    sp.mode.x = sp.mode.y = sp.mode.z = StabMode.ABS
    sp.position.x, sp.position.y, sp.position.z = x, y, z
    sp.mode.yaw = StabMode.ABS
    sp.attitude.yaw = yaw


def quat_decompress(comp: int) -> tuple[float, float, float, float]:
    """``quatdecompress`` (quatcompress.h), in float32: (x, y, z, w)."""
    mask = (1 << 9) - 1
    i_largest = (comp >> 30) & 0x3
    q = [F32(0.0)] * 4
    sum_squares = F32(0.0)
    for i in (3, 2, 1, 0):
        if i == i_largest:
            continue
        mag, negbit = comp & mask, (comp >> 9) & 0x1
        comp >>= 10
        value = F32(np.sqrt(0.5)) * F32(mag) / F32(mask)
        q[i] = -value if negbit else value
        sum_squares = F32(sum_squares + q[i] * q[i])
    rest = float(F32(1.0) - sum_squares)  # below 0 for three large components: NaN, as sqrtf
    q[i_largest] = F32(math.sqrt(rest)) if rest >= 0.0 else F32(math.nan)
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def _full_state(sp: Setpoint, data: bytes) -> None:
    if len(data) != _FULL_STATE.size:
        raise DecodeError(f"full-state setpoint of {len(data)} data bytes, "
                          f"needs {_FULL_STATE.size}")
    x, y, z, vx, vy, vz, ax, ay, az, quat, rr, rp, ry = _FULL_STATE.unpack(data)
    k = F32(1000.0)
    for axis, p, v, a in (("x", x, vx, ax), ("y", y, vy, ay), ("z", z, vz, az)):
        setattr(sp.mode, axis, StabMode.ABS)
        setattr(sp.position, axis, float(F32(p) / k))
        setattr(sp.velocity, axis, float(F32(v) / k))
        setattr(sp.acceleration, axis, float(F32(a) / k))
        setattr(sp.jerk, axis, 0.0)
    millirad2deg = F32(180.0) / (F32(np.pi) * k)
    sp.attitude_rate.roll = float(millirad2deg * F32(rr))
    sp.attitude_rate.pitch = float(millirad2deg * F32(rp))
    sp.attitude_rate.yaw = float(millirad2deg * F32(ry))
    sp.attitude_quaternion = Quaternion(*quat_decompress(quat))
    sp.mode.quat = StabMode.ABS
    sp.mode.roll = sp.mode.pitch = sp.mode.yaw = StabMode.DISABLE


def _manual(sp: Setpoint, data: bytes) -> None:
    if len(data) != _MANUAL.size:
        raise DecodeError(f"manual setpoint of {len(data)} data bytes, needs {_MANUAL.size}")
    roll, pitch, yawrate, thrust, rate = _MANUAL.unpack(data)
    if rate:
        sp.mode.roll = sp.mode.pitch = StabMode.VELOCITY
        sp.attitude_rate.roll, sp.attitude_rate.pitch = roll, pitch
    else:
        sp.mode.roll = sp.mode.pitch = StabMode.ABS
        sp.attitude.roll, sp.attitude.pitch = roll, pitch
    sp.mode.yaw = StabMode.VELOCITY
    sp.attitude_rate.yaw = yawrate
    sp.thrust = float(thrust)


def _unit(value: int, midpoint: float, span: float) -> F32:
    return (F32(value) - F32(midpoint)) / F32(span)


def _cppm(sp: Setpoint, data: bytes) -> None:
    if len(data) < 9:
        raise DecodeError(f"cppm setpoint of {len(data)} data bytes, needs at least 9")
    n_aux = data[0] & 0x0F
    if len(data) != 9 + 2 * n_aux or n_aux > MAX_AUX_RC_CHANNELS:
        raise DecodeError(f"cppm setpoint of {len(data)} data bytes for {n_aux} aux channels")
    roll_ch, pitch_ch, yaw_ch, thrust_ch = struct.unpack_from("<HHHH", data, 1)
    aux0 = struct.unpack_from("<H", data, 9)[0] if n_aux >= 1 else None
    self_level = not (aux0 is not None and aux0 < 1500)
    sp.mode.x = sp.mode.y = sp.mode.z = StabMode.DISABLE
    sp.mode.yaw = StabMode.VELOCITY
    sp.mode.roll = sp.mode.pitch = StabMode.ABS if self_level else StabMode.VELOCITY
    if self_level:
        sp.attitude.roll = float(-_unit(roll_ch, 1500, 500) * F32(CPPM_ROLL_ANGLE))
        sp.attitude.pitch = float(-_unit(pitch_ch, 1500, 500) * F32(CPPM_PITCH_ANGLE))
    else:
        sp.attitude_rate.roll = float(-_unit(roll_ch, 1500, 500) * F32(CPPM_ROLL_RATE))
        sp.attitude_rate.pitch = float(-_unit(pitch_ch, 1500, 500) * F32(CPPM_PITCH_RATE))
    sp.attitude_rate.yaw = float(-_unit(yaw_ch, 1500, 500) * F32(CPPM_YAW_RATE))
    sp.thrust = max(0.0, float(_unit(thrust_ch, 1000, 1000) * F32(UINT16_MAX)))


_DECODERS: dict[int, Callable[[Setpoint, bytes], None]] = {
    STOP: lambda sp, data: None,
    LEGACY_VELOCITY_WORLD: lambda sp, data: _velocity(sp, data, -1.0),
    LEGACY_ZDISTANCE: lambda sp, data: _zdistance(sp, data, -1.0),
    CPPM_EMU: _cppm,
    ALT_HOLD: _alt_hold,
    LEGACY_HOVER: lambda sp, data: _hover(sp, data, -1.0),
    FULL_STATE: _full_state,
    POSITION: _position,
    VELOCITY_WORLD: lambda sp, data: _velocity(sp, data, 1.0),
    ZDISTANCE: lambda sp, data: _zdistance(sp, data, 1.0),
    HOVER: lambda sp, data: _hover(sp, data, 1.0),
    MANUAL: _manual,
}
TYPE_NAMES = {
    STOP: "stop", LEGACY_VELOCITY_WORLD: "legacy velocity world",
    LEGACY_ZDISTANCE: "legacy z-distance", CPPM_EMU: "cppm", ALT_HOLD: "altitude hold",
    LEGACY_HOVER: "legacy hover", FULL_STATE: "full state", POSITION: "position",
    VELOCITY_WORLD: "velocity world", ZDISTANCE: "z-distance", HOVER: "hover", MANUAL: "manual",
}


def decode_setpoint(payload: bytes) -> Decoded:
    """A channel-0 payload ``[type, data...]`` as the firmware decodes it. DecodeError for an
    empty payload or a length the firmware would assert on."""
    if not payload:
        raise DecodeError("generic setpoint without a type byte")
    sp = cleared_setpoint()
    decoder = _DECODERS.get(payload[0])
    if decoder is None:
        return Decoded(sp, known=False)
    decoder(sp, payload[1:])
    return Decoded(sp, known=True)


def decode_notify_stop(payload: bytes) -> int:
    """The ``remain_valid_ms`` of a meta notify-setpoint-stop ``[0, u32]``; DecodeError else."""
    if len(payload) != 5 or payload[0] != META_NOTIFY_SETPOINTS_STOP:
        raise DecodeError(f"meta command {payload[:1].hex() or 'none'} of {len(payload)} bytes; "
                          "only notify-setpoint-stop [00, u32] exists")
    return struct.unpack_from("<I", payload, 1)[0]
