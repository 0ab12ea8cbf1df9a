"""The onboard attitude and rate PID cascade of the Crazyflie, in two firmware profiles.

``cf1_2014`` is the thesis-era firmware (2014.12): sensor fusion and attitude PID at 250 Hz,
rate PID at 500 Hz, derivative on the error, yaw in rate mode (the yaw-rate setpoint goes
straight to the yaw-rate PID), each motor clamped on its own.
``cf2`` is the current firmware: attitude and rate PID both at 500 Hz, derivative on the
measurement, the yaw-rate setpoint integrated into a yaw-angle setpoint, the motor excess
shifted off all four.

Sources: bitcraze/crazyflie-firmware ``pid.c``, ``controller_pid.c``/``attitude_pid_controller.c``
(gains from the 2014.12 tag and ``platform_defaults_cf2.h``), summarised in shared/FACTS.md.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from nanoflie.control.mixer import SaturationMode, mix_x
from nanoflie.control.pid import (
    DerivativeMode,
    PidGains,
    PidState,
    pid_step,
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
    rate_hz=500.0,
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
    rate_hz=500.0,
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


class AttitudeRateController:
    """The firmware's attitude PID feeding the rate PID, and the X mixer.

    Call :meth:`attitude_update` at ``profile.attitude_hz`` and :meth:`rate_update` at
    ``profile.rate_hz``. Angles in degrees as the firmware's Euler output: roll +right side
    down, pitch +nose up, yaw +CCW. Gyro in deg/s in the body frame (x fwd, y left, z up).
    """

    def __init__(self, profile: FirmwareProfile):
        self.profile = profile
        self._att = (PidState(), PidState(), PidState())
        self._rate = (PidState(), PidState(), PidState())
        self.roll_rate_desired = 0.0
        self.pitch_rate_desired = 0.0
        self.yaw_rate_desired = 0.0
        self.yaw_desired = 0.0
        self.out_roll = 0.0
        self.out_pitch = 0.0
        self.out_yaw = 0.0

    def set_gains(self, **changes: PidGains) -> None:
        """Replace gains at run time (the ``pid_attitude.*`` and ``pid_rate.*`` params)."""
        self.profile = replace(self.profile, **changes)

    def reset(self, yaw_actual_deg: float) -> None:
        """Thrust 0: reset all PIDs and hold the current yaw (firmware behaviour)."""
        for s in self._att + self._rate:
            s.reset()
        self.roll_rate_desired = self.pitch_rate_desired = self.yaw_rate_desired = 0.0
        self.out_roll = self.out_pitch = self.out_yaw = 0.0
        self.yaw_desired = yaw_actual_deg

    def attitude_update(self, cmd: AttitudeCommand, roll: float, pitch: float, yaw: float) -> None:
        prof = self.profile
        dt = 1.0 / prof.attitude_hz
        d = prof.derivative
        self.roll_rate_desired = pid_step(self._att[0], cmd.roll_deg, roll, dt, prof.att_roll, d)
        self.pitch_rate_desired = pid_step(
            self._att[1], cmd.pitch_deg, pitch, dt, prof.att_pitch, d
        )
        if prof.yaw_mode == "rate":
            self.yaw_rate_desired = cmd.yawrate_deg_s
        else:
            self.yaw_desired = wrap_deg(self.yaw_desired + cmd.yawrate_deg_s * dt)
            err = wrap_deg(self.yaw_desired - yaw)
            self.yaw_rate_desired = pid_step(self._att[2], 0.0, yaw, dt, prof.att_yaw, d, error=err)

    def rate_update(self, gyro_x: float, gyro_y: float, gyro_z: float) -> None:
        """Rate PID on gyro (x, -y, z) deg/s; outputs saturate to int16."""
        prof = self.profile
        dt = 1.0 / prof.rate_hz
        d = prof.derivative
        self.out_roll = saturate_int16(
            pid_step(self._rate[0], self.roll_rate_desired, gyro_x, dt, prof.rate_roll, d)
        )
        self.out_pitch = saturate_int16(
            pid_step(self._rate[1], self.pitch_rate_desired, -gyro_y, dt, prof.rate_pitch, d)
        )
        self.out_yaw = saturate_int16(
            pid_step(self._rate[2], self.yaw_rate_desired, gyro_z, dt, prof.rate_yaw, d)
        )

    def rate_update_mix(
        self, gyro_x: float, gyro_y: float, gyro_z: float, thrust: float
    ) -> tuple[int, int, int, int]:
        """:meth:`rate_update` then :meth:`mix` (the simulator's 500 Hz call)."""
        self.rate_update(gyro_x, gyro_y, gyro_z)
        return self.mix(thrust)

    def mix(self, thrust: float) -> tuple[int, int, int, int]:
        """Distribute power; control.yaw = -yaw output as the firmware does."""
        return mix_x(thrust, self.out_roll, self.out_pitch, -self.out_yaw, self.profile.saturation)

