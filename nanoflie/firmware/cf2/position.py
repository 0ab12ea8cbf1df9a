"""The position and velocity PIDs (``position_controller_pid.c``), run at 100 Hz.

x and y are controlled in the body-yaw-aligned frame (the world frame turned by the
estimated yaw), z in the world frame. The position loop gives a velocity setpoint (limited
to ``xVelMax``/``yVelMax``/``max(zVelMax, 0.5)`` times 1.1), the velocity loop gives pitch
and roll in degrees (limited to ``pLimit``/``rLimit``; the PID output itself to 1.1 times
that) and the thrust ``vz_pid * 1000 + thrustBase``, at least ``thrustMin``, in
[0, 65535]. The build without ``CONFIG_CONTROLLER_PID_IMPROVED_BARO_Z_HOLD`` (the default).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nanoflie.firmware.cf2.filters import ZERO, F, constrain, cosf, fmaxf, sinf
from nanoflie.firmware.cf2.pid import Pid
from nanoflie.firmware.cf2.types import Attitude, Setpoint, StabMode, State

POSITION_RATE = 100  # Hz
DT = F(1.0) / F(POSITION_RATE)

# platform_defaults_cf2.h: (kp, ki, kd, kff)
PID_VEL_X = (25.0, 1.0, 0.0, 0.0)
PID_VEL_Y = (25.0, 1.0, 0.0, 0.0)
PID_VEL_Z = (25.0, 15.0, 0.0, 0.0)
PID_POS_X = (2.0, 0.0, 0.0, 0.0)
PID_POS_Y = (2.0, 0.0, 0.0, 0.0)
PID_POS_Z = (2.0, 0.5, 0.0, 0.0)
PID_VEL_ROLL_MAX = 20.0
PID_VEL_PITCH_MAX = 20.0
PID_VEL_THRUST_BASE = 36000
PID_VEL_THRUST_MIN = 20000
PID_POS_VEL_MAX = 1.0  # x, y and z
# platform_defaults.h: the D-term filters, all on at 20 Hz
PID_FILT_ENABLE = True
PID_FILT_CUTOFF = 20.0

_PI_F = F(3.141592653589793)  # (float)M_PI
_180 = F(180.0)
_OVERHEAD = F(1.10)
_HALF = F(0.5)
THRUST_SCALE = F(1000.0)
_VZ_LIMIT = F(32767) / THRUST_SCALE  # UINT16_MAX / 2 / thrustScale
_UINT16_MAX_F = F(65535.0)


@dataclass
class PidAxis:
    """``struct pidAxis_s``."""

    pid: Pid
    setpoint: np.float32 = ZERO


def _axis(gains: tuple[float, float, float, float]) -> PidAxis:
    return PidAxis(Pid(*gains, dt=DT))


@dataclass
class PositionController:
    """The module's statics (``this``, the limits and the logged body-frame state)."""

    pidVX: PidAxis = field(default_factory=lambda: _axis(PID_VEL_X))
    pidVY: PidAxis = field(default_factory=lambda: _axis(PID_VEL_Y))
    pidVZ: PidAxis = field(default_factory=lambda: _axis(PID_VEL_Z))
    pidX: PidAxis = field(default_factory=lambda: _axis(PID_POS_X))
    pidY: PidAxis = field(default_factory=lambda: _axis(PID_POS_Y))
    pidZ: PidAxis = field(default_factory=lambda: _axis(PID_POS_Z))
    thrustBase: int = PID_VEL_THRUST_BASE  # uint16
    thrustMin: int = PID_VEL_THRUST_MIN  # uint16
    rLimit: np.float32 = F(PID_VEL_ROLL_MAX)
    pLimit: np.float32 = F(PID_VEL_PITCH_MAX)
    xVelMax: np.float32 = F(PID_POS_VEL_MAX)
    yVelMax: np.float32 = F(PID_POS_VEL_MAX)
    zVelMax: np.float32 = F(PID_POS_VEL_MAX)
    # logged (posCtl.bodyX ...)
    state_body_x: np.float32 = ZERO
    state_body_y: np.float32 = ZERO
    state_body_vx: np.float32 = ZERO
    state_body_vy: np.float32 = ZERO

    def _filtered(self):
        return (
            (self.pidX, PID_FILT_CUTOFF),
            (self.pidY, PID_FILT_CUTOFF),
            (self.pidZ, PID_FILT_CUTOFF),
            (self.pidVX, PID_FILT_CUTOFF),
            (self.pidVY, PID_FILT_CUTOFF),
            (self.pidVZ, PID_FILT_CUTOFF),
        )

    def init(self) -> None:
        """``positionControllerInit``: pidInit on all six (filters at 100 Hz)."""
        for axis, cutoff in self._filtered():
            p = axis.pid
            p.init(
                axis.setpoint, p.kp, p.ki, p.kd, p.kff, p.dt, POSITION_RATE, cutoff, PID_FILT_ENABLE
            )

    def reset_all_pid(self, x: float, y: float, z: float) -> None:
        """``positionControllerResetAllPID``."""
        self.pidX.pid.reset(x)
        self.pidY.pid.reset(y)
        self.pidZ.pid.reset(z)
        self.pidVX.pid.reset(0.0)
        self.pidVY.pid.reset(0.0)
        self.pidVZ.pid.reset(0.0)

    def reset_all_filters(self) -> None:
        """``positionControllerResetAllfilters``: the D filters' state back to zero."""
        for axis, cutoff in self._filtered():
            axis.pid.filter_reset(POSITION_RATE, cutoff, PID_FILT_ENABLE)

    @staticmethod
    def _run(inp: np.float32, axis: PidAxis, setpoint: np.float32) -> np.float32:
        axis.setpoint = setpoint
        axis.pid.set_desired(setpoint)
        return axis.pid.update(inp, False)

    def position(self, attitude: Attitude, setpoint: Setpoint, state: State) -> np.float32:
        """``positionController``: writes roll/pitch (deg) into ``attitude``, returns thrust."""
        self.pidX.pid.outputLimit = self.xVelMax * _OVERHEAD
        self.pidY.pid.outputLimit = self.yVelMax * _OVERHEAD
        self.pidZ.pid.outputLimit = fmaxf(self.zVelMax, _HALF) * _OVERHEAD
        yaw = F(state.attitude.yaw) * _PI_F / _180
        cosyaw, sinyaw = cosf(yaw), sinf(yaw)
        spx, spy = F(setpoint.position.x), F(setpoint.position.y)
        setp_body_x = spx * cosyaw + spy * sinyaw
        setp_body_y = -spx * sinyaw + spy * cosyaw
        px, py = F(state.position.x), F(state.position.y)
        self.state_body_x = px * cosyaw + py * sinyaw
        self.state_body_y = -px * sinyaw + py * cosyaw
        gvx, gvy = F(setpoint.velocity.x), F(setpoint.velocity.y)
        vx, vy, vz = gvx, gvy, F(setpoint.velocity.z)
        if setpoint.mode.x == StabMode.ABS:
            vx = self._run(self.state_body_x, self.pidX, setp_body_x)
        elif not setpoint.velocity_body:
            vx = gvx * cosyaw + gvy * sinyaw
        if setpoint.mode.y == StabMode.ABS:
            vy = self._run(self.state_body_y, self.pidY, setp_body_y)
        elif not setpoint.velocity_body:
            vy = gvy * cosyaw - gvx * sinyaw
        if setpoint.mode.z == StabMode.ABS:
            vz = self._run(F(state.position.z), self.pidZ, F(setpoint.position.z))
        return self.velocity(attitude, vx, vy, vz, state)

    def velocity(
        self, attitude: Attitude, vx: np.float32, vy: np.float32, vz: np.float32, state: State
    ) -> np.float32:
        """``velocityController`` on a body-yaw-aligned x/y, world z velocity setpoint."""
        self.pidVX.pid.outputLimit = self.pLimit * _OVERHEAD
        self.pidVY.pid.outputLimit = self.rLimit * _OVERHEAD
        self.pidVZ.pid.outputLimit = _VZ_LIMIT
        yaw = F(state.attitude.yaw) * _PI_F / _180
        cosyaw, sinyaw = cosf(yaw), sinf(yaw)
        svx, svy = F(state.velocity.x), F(state.velocity.y)
        self.state_body_vx = svx * cosyaw + svy * sinyaw
        self.state_body_vy = -svx * sinyaw + svy * cosyaw
        pitch = -self._run(self.state_body_vx, self.pidVX, vx)
        roll = -self._run(self.state_body_vy, self.pidVY, vy)
        attitude.roll = constrain(roll, -self.rLimit, self.rLimit)
        attitude.pitch = constrain(pitch, -self.pLimit, self.pLimit)
        thrust_raw = self._run(F(state.velocity.z), self.pidVZ, vz)
        thrust = thrust_raw * THRUST_SCALE + F(self.thrustBase)
        if thrust < F(self.thrustMin):
            thrust = F(self.thrustMin)
        return constrain(thrust, ZERO, _UINT16_MAX_F)
