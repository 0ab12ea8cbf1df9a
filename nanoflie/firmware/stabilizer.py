"""The onboard attitude and rate PID cascade of the Crazyflie, in two firmware profiles.

``cf1_2014`` is the thesis-era firmware (2014.12): sensor fusion and attitude PID at 250 Hz,
rate PID at 500 Hz, derivative on the error, yaw in rate mode (the yaw-rate setpoint goes
straight to the yaw-rate PID), each motor clamped on its own.
``cf2`` is the current firmware: attitude and rate PID both at 500 Hz, derivative on the
measurement, the yaw-rate setpoint integrated into a yaw-angle setpoint, the motor excess
shifted off all four.

Sources: bitcraze/crazyflie-firmware ``pid.c``, ``controller_pid.c``/``attitude_pid_controller.c``
(gains from the 2014.12 tag and ``platform_defaults_cf2.h``), in docs/facts.md "Onboard firmware".
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from nanoflie.core.jit import array_property, njit
from nanoflie.firmware.mixer import SaturationMode, mix_kernel
from nanoflie.firmware.options import RATE_LOOP_HZ
from nanoflie.firmware.pid import (
    DerivativeMode,
    PidGains,
    PidState,
    pid_kernel,
    saturate_int16,
    wrap_deg,
)

ProfileName = Literal["cf1_2014", "cf2"]


@dataclass(frozen=True)
class FirmwareProfile:
    name: str
    attitude_hz: float
    rate_hz: float
    fusion_hz: float
    derivative: DerivativeMode
    yaw_mode: Literal["rate", "angle"]
    saturation: SaturationMode
    rate_roll: PidGains
    rate_pitch: PidGains
    rate_yaw: PidGains
    att_roll: PidGains
    att_pitch: PidGains
    att_yaw: PidGains
    mahony_two_kp: float = 0.8
    mahony_two_ki: float = 0.002
    battery_compensation: bool = False


CF1_2014 = FirmwareProfile(
    name="cf1_2014",
    attitude_hz=250.0,
    rate_hz=RATE_LOOP_HZ["cf1_2014"],
    fusion_hz=250.0,
    derivative="error",
    yaw_mode="rate",
    saturation="clamp",
    rate_roll=PidGains(70.0, 0.0, 0.0, 100.0),
    rate_pitch=PidGains(70.0, 0.0, 0.0, 100.0),
    rate_yaw=PidGains(70.0, 50.0, 0.0, 500.0),
    att_roll=PidGains(3.5, 2.0, 0.0, 20.0),
    att_pitch=PidGains(3.5, 2.0, 0.0, 20.0),
    att_yaw=PidGains(0.0, 0.0, 0.0, 360.0),  # unused: yaw in rate mode
)

CF2 = FirmwareProfile(
    name="cf2",
    attitude_hz=500.0,
    rate_hz=RATE_LOOP_HZ["cf2"],
    fusion_hz=500.0,
    derivative="measurement",
    yaw_mode="angle",
    saturation="shift",
    rate_roll=PidGains(250.0, 500.0, 2.5, 33.3),
    rate_pitch=PidGains(250.0, 500.0, 2.5, 33.3),
    rate_yaw=PidGains(120.0, 16.7, 0.0, 166.7),
    att_roll=PidGains(6.0, 3.0, 0.0, 20.0),
    att_pitch=PidGains(6.0, 3.0, 0.0, 20.0),
    att_yaw=PidGains(6.0, 1.0, 0.35, 360.0),
    battery_compensation=True,
)

PROFILES: dict[str, FirmwareProfile] = {"cf1_2014": CF1_2014, "cf2": CF2}


def get_profile(name: str) -> FirmwareProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(
            f"unknown firmware profile {name!r}; allowed: {', '.join(PROFILES)}"
        ) from None


@dataclass(frozen=True)
class AttitudeCommand:
    """What the commander hands the stabiliser, in the firmware's internal convention.

    roll_deg: +right side down; pitch_deg: +nose UP (the firmware's legacy-inverted pitch);
    yawrate_deg_s: +counter-clockwise seen from above; thrust: 0..60000.
    """

    roll_deg: float
    pitch_deg: float
    yawrate_deg_s: float
    thrust: float


# The profile's modes as bits, for the compiled firmware tick (``mode_flags``).
MODE_ON_ERROR = 4
MODE_YAW_RATE = 8
MODE_SHIFT = 16
MODE_VBAT_COMP = 32


class AttitudeRateController:
    """The firmware's attitude PID feeding the rate PID, and the X mixer.

    Call :meth:`attitude_update` at ``profile.attitude_hz`` and :meth:`rate_update` at
    ``profile.rate_hz``. Angles in degrees as the firmware's Euler output: roll +right side
    down, pitch +nose up, yaw +CCW. Gyro in deg/s in the body frame (x fwd, y left, z up).

    The state is in arrays that the compiled kernels below update in place: ``pid`` (one
    :class:`PidState` row each for attitude roll, pitch, yaw and rate roll, pitch, yaw),
    ``gains`` (kp, ki, kd, i_limit, output_limit per row) and ``out`` (the desired roll, pitch
    and yaw rates, the yaw setpoint, and the roll, pitch and yaw outputs).
    """

    def __init__(self, profile: FirmwareProfile):
        self.pid = np.zeros((6, 7))
        self.gains = np.zeros((6, 5))
        self.out = np.zeros(7)
        self._att = tuple(PidState(self.pid[i]) for i in range(3))
        self._rate = tuple(PidState(self.pid[i]) for i in range(3, 6))
        self._use_profile(profile)

    def _use_profile(self, profile: FirmwareProfile) -> None:
        self.profile = profile
        rows = (
            profile.att_roll,
            profile.att_pitch,
            profile.att_yaw,
            profile.rate_roll,
            profile.rate_pitch,
            profile.rate_yaw,
        )
        for i, g in enumerate(rows):
            self.gains[i] = (g.kp, g.ki, g.kd, g.i_limit, g.output_limit)
        self.on_error = profile.derivative == "error"
        self.yaw_rate_mode = profile.yaw_mode == "rate"
        self.shift = profile.saturation == "shift"
        self.mode_flags = (
            (MODE_ON_ERROR if self.on_error else 0)
            | (MODE_YAW_RATE if self.yaw_rate_mode else 0)
            | (MODE_SHIFT if self.shift else 0)
            | (MODE_VBAT_COMP if profile.battery_compensation else 0)
        )

    def set_gains(self, **changes: PidGains) -> None:
        """Replace gains at run time (the ``pid_attitude.*`` and ``pid_rate.*`` params)."""
        self._use_profile(replace(self.profile, **changes))

    def reset(self, yaw_actual_deg: float) -> None:
        """Thrust 0: reset all PIDs and hold the current yaw (firmware behaviour)."""
        self.pid[:] = 0.0
        self.out[:] = 0.0
        self.out[3] = yaw_actual_deg

    def attitude_update(self, cmd: AttitudeCommand, roll: float, pitch: float, yaw: float) -> None:
        attitude_kernel(
            self.pid,
            self.gains,
            self.out,
            float(cmd.roll_deg),
            float(cmd.pitch_deg),
            float(cmd.yawrate_deg_s),
            float(roll),
            float(pitch),
            float(yaw),
            1.0 / self.profile.attitude_hz,
            self.on_error,
            self.yaw_rate_mode,
        )

    def rate_update(self, gyro_x: float, gyro_y: float, gyro_z: float) -> None:
        """Rate PID on gyro (x, -y, z) deg/s; outputs saturate to int16."""
        rate_kernel(
            self.pid,
            self.gains,
            self.out,
            float(gyro_x),
            float(gyro_y),
            float(gyro_z),
            1.0 / self.profile.rate_hz,
            self.on_error,
        )

    def mix(self, thrust: float) -> tuple[int, int, int, int]:
        """Distribute power; control.yaw = -yaw output as the firmware does."""
        o = self.out
        return mix_kernel(float(thrust), o[4], o[5], -o[6], self.shift)


for _i, (_name, _doc) in enumerate(
    (
        ("roll_rate_desired", "deg/s, from the attitude PID (or the rates action level)"),
        ("pitch_rate_desired", "deg/s, firmware pitch convention (+nose up)"),
        ("yaw_rate_desired", "deg/s, +CCW"),
        ("yaw_desired", "deg: the yaw setpoint in angle mode"),
        ("out_roll", "rate PID output, int16 range"),
        ("out_pitch", "rate PID output, int16 range"),
        ("out_yaw", "rate PID output, int16 range"),
    )
):
    setattr(AttitudeRateController, _name, array_property("out", _i, _doc))


@njit
def _pid_row(
    st: np.ndarray, g: np.ndarray, desired: float, measured: float, dt: float, on_error: bool
) -> float:
    return pid_kernel(st, desired, measured, dt, g[0], g[1], g[2], g[3], g[4], on_error, False, 0.0)


@njit
def attitude_kernel(
    pid: np.ndarray,
    gains: np.ndarray,
    out: np.ndarray,
    roll_cmd: float,
    pitch_cmd: float,
    yawrate_cmd: float,
    roll: float,
    pitch: float,
    yaw: float,
    dt: float,
    on_error: bool,
    yaw_rate_mode: bool,
) -> None:
    """The attitude PID: angle errors to desired rates (``out[0:4]``)."""
    out[0] = _pid_row(pid[0], gains[0], roll_cmd, roll, dt, on_error)
    out[1] = _pid_row(pid[1], gains[1], pitch_cmd, pitch, dt, on_error)
    if yaw_rate_mode:
        out[2] = yawrate_cmd
    else:
        out[3] = wrap_deg(out[3] + yawrate_cmd * dt)
        err = wrap_deg(out[3] - yaw)
        g = gains[2]
        out[2] = pid_kernel(pid[2], 0.0, yaw, dt, g[0], g[1], g[2], g[3], g[4], on_error, True, err)


@njit
def rate_kernel(
    pid: np.ndarray,
    gains: np.ndarray,
    out: np.ndarray,
    gyro_x: float,
    gyro_y: float,
    gyro_z: float,
    dt: float,
    on_error: bool,
) -> None:
    """The rate PID on gyro (x, -y, z) deg/s into ``out[4:7]``, saturated to int16."""
    out[4] = saturate_int16(_pid_row(pid[3], gains[3], out[0], gyro_x, dt, on_error))
    out[5] = saturate_int16(_pid_row(pid[4], gains[4], out[1], -gyro_y, dt, on_error))
    out[6] = saturate_int16(_pid_row(pid[5], gains[5], out[2], gyro_z, dt, on_error))
