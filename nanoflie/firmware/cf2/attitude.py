"""The attitude and attitude-rate PIDs (``attitude_pid_controller.c``).

Gains and limits are the cf2 platform's (``platform_defaults_cf2.h``); the filters and
``yawMaxDelta`` are ``platform_defaults.h``'s. Both filters are off by default, and their
enable flags and cutoffs act only in :meth:`AttitudeController.init`, which (as in the C)
runs once: writing the params later changes nothing until a reboot.

Angles in degrees, rates in deg/s, in the legacy CF2 frame of ``state_t`` (pitch inverted).
"""

from __future__ import annotations

import numpy as np

from nanoflie.firmware.cf2.filters import INT16_MAX_F, F
from nanoflie.firmware.cf2.guard import to_int
from nanoflie.firmware.cf2.pid import Pid

ATTITUDE_RATE = 500  # Hz, stabilizer_types.h

# platform_defaults_cf2.h: (kp, ki, kd, kff, integration limit)
PID_ROLL_RATE = (250.0, 500.0, 2.5, 0.0, 33.3)
PID_PITCH_RATE = (250.0, 500.0, 2.5, 0.0, 33.3)
PID_YAW_RATE = (120.0, 16.7, 0.0, 0.0, 166.7)
PID_ROLL = (6.0, 3.0, 0.0, 0.0, 20.0)
PID_PITCH = (6.0, 3.0, 0.0, 0.0, 20.0)
PID_YAW = (6.0, 1.0, 0.35, 0.0, 360.0)

# platform_defaults.h
ATTITUDE_LPF_CUTOFF_FREQ = 15.0
ATTITUDE_LPF_ENABLE = False
ATTITUDE_ROLL_RATE_LPF_CUTOFF_FREQ = 30.0
ATTITUDE_PITCH_RATE_LPF_CUTOFF_FREQ = 30.0
ATTITUDE_YAW_RATE_LPF_CUTOFF_FREQ = 30.0
ATTITUDE_RATE_LPF_ENABLE = False
YAW_MAX_DELTA = 0.0


def saturate_signed_int16(value: np.float32) -> int:
    """``saturateSignedInt16``: clamp to [-32767, 32767] (not -32768), then truncate; NaN
    (which the clamps let through) converts to 0, as the STM32's ``VCVT`` does."""
    if value > INT16_MAX_F:
        return 32767
    if value < -INT16_MAX_F:
        return -32767
    return to_int(value)  # toward zero, as the C cast


def _pid(gains: tuple[float, float, float, float, float]) -> Pid:
    kp, ki, kd, kff, _ = gains
    return Pid(kp, ki, kd, kff)


class AttitudeController:
    """The six attitude PIDs and the int16 actuator outputs, as the C module's statics."""

    def __init__(self) -> None:
        self.att_filt_enable = ATTITUDE_LPF_ENABLE
        self.rate_filt_enable = ATTITUDE_RATE_LPF_ENABLE
        self.att_filt_cutoff = F(ATTITUDE_LPF_CUTOFF_FREQ)
        self.omx_filt_cutoff = F(ATTITUDE_ROLL_RATE_LPF_CUTOFF_FREQ)
        self.omy_filt_cutoff = F(ATTITUDE_PITCH_RATE_LPF_CUTOFF_FREQ)
        self.omz_filt_cutoff = F(ATTITUDE_YAW_RATE_LPF_CUTOFF_FREQ)
        self.yaw_max_delta = F(YAW_MAX_DELTA)
        self.pid_roll_rate = _pid(PID_ROLL_RATE)
        self.pid_pitch_rate = _pid(PID_PITCH_RATE)
        self.pid_yaw_rate = _pid(PID_YAW_RATE)
        self.pid_roll = _pid(PID_ROLL)
        self.pid_pitch = _pid(PID_PITCH)
        self.pid_yaw = _pid(PID_YAW)
        self.roll_output = 0
        self.pitch_output = 0
        self.yaw_output = 0
        self.is_init = False

    def init(self, update_dt: float) -> None:
        """``attitudeControllerInit`` (a no-op after the first call)."""
        if self.is_init:
            return
        rates = (
            (self.pid_roll_rate, self.omx_filt_cutoff, PID_ROLL_RATE),
            (self.pid_pitch_rate, self.omy_filt_cutoff, PID_PITCH_RATE),
            (self.pid_yaw_rate, self.omz_filt_cutoff, PID_YAW_RATE),
        )
        for pid, cutoff, gains in rates:
            pid.init(
                0.0,
                pid.kp,
                pid.ki,
                pid.kd,
                pid.kff,
                update_dt,
                ATTITUDE_RATE,
                cutoff,
                self.rate_filt_enable,
            )
            pid.set_integral_limit(gains[4])
        for pid, gains in (
            (self.pid_roll, PID_ROLL),
            (self.pid_pitch, PID_PITCH),
            (self.pid_yaw, PID_YAW),
        ):
            pid.init(
                0.0,
                pid.kp,
                pid.ki,
                pid.kd,
                pid.kff,
                update_dt,
                ATTITUDE_RATE,
                self.att_filt_cutoff,
                self.att_filt_enable,
            )
            pid.set_integral_limit(gains[4])
        self.is_init = True

    def correct_rate_pid(
        self,
        roll_rate_actual: np.float32,
        pitch_rate_actual: np.float32,
        yaw_rate_actual: np.float32,
        roll_rate_desired: np.float32,
        pitch_rate_desired: np.float32,
        yaw_rate_desired: np.float32,
    ) -> None:
        """``attitudeControllerCorrectRatePID``: updates the int16 outputs."""
        self.pid_roll_rate.set_desired(roll_rate_desired)
        self.roll_output = saturate_signed_int16(self.pid_roll_rate.update(roll_rate_actual, False))
        self.pid_pitch_rate.set_desired(pitch_rate_desired)
        self.pitch_output = saturate_signed_int16(
            self.pid_pitch_rate.update(pitch_rate_actual, False)
        )
        self.pid_yaw_rate.set_desired(yaw_rate_desired)
        self.yaw_output = saturate_signed_int16(self.pid_yaw_rate.update(yaw_rate_actual, False))

    def correct_attitude_pid(
        self,
        roll_actual: np.float32,
        pitch_actual: np.float32,
        yaw_actual: np.float32,
        roll_desired: np.float32,
        pitch_desired: np.float32,
        yaw_desired: np.float32,
    ) -> tuple[np.float32, np.float32, np.float32]:
        """``attitudeControllerCorrectAttitudePID``: returns the desired rates (deg/s)."""
        self.pid_roll.set_desired(roll_desired)
        roll_rate = self.pid_roll.update(roll_actual, False)
        self.pid_pitch.set_desired(pitch_desired)
        pitch_rate = self.pid_pitch.update(pitch_actual, False)
        self.pid_yaw.set_desired(yaw_desired)
        yaw_rate = self.pid_yaw.update(yaw_actual, True)
        return roll_rate, pitch_rate, yaw_rate

    def reset_roll_attitude_pid(self, roll_actual: float) -> None:
        self.pid_roll.reset(roll_actual)

    def reset_pitch_attitude_pid(self, pitch_actual: float) -> None:
        self.pid_pitch.reset(pitch_actual)

    def reset_all_pid(self, roll_actual: float, pitch_actual: float, yaw_actual: float) -> None:
        """``attitudeControllerResetAllPID``: the rate PIDs restart from a measurement of 0."""
        self.pid_roll.reset(roll_actual)
        self.pid_pitch.reset(pitch_actual)
        self.pid_yaw.reset(yaw_actual)
        self.pid_roll_rate.reset(0.0)
        self.pid_pitch_rate.reset(0.0)
        self.pid_yaw_rate.reset(0.0)

    def actuator_output(self) -> tuple[int, int, int]:
        """``attitudeControllerGetActuatorOutput``: (roll, pitch, yaw) int16."""
        return self.roll_output, self.pitch_output, self.yaw_output
