"""``controller_pid.c``: the cascaded PID controller as the current firmware runs it.

The firmware's stabilizer loop runs at 1000 Hz and numbers its steps from 1
(``stabilizerStep``); the controller runs the attitude and rate PIDs on the steps where
``RATE_DO_EXECUTE(500, step)`` holds (even steps) and the position and velocity PIDs on those
where ``RATE_DO_EXECUTE(100, step)`` holds (every tenth). On the other steps it only copies
the last thrust into the output, so the result of an odd step equals that of the even step
before it as long as the setpoint did not change in between.

A caller running at 500 Hz therefore passes the firmware step of each of its calls,
``tick = 2 * k`` for its k-th call (k = 1, 2, ...): every call runs the attitude loop and
every fifth the position loop, as on the vehicle. Pass the same :class:`Control` object on
every call: as the firmware's static ``control_t``, the roll, pitch and yaw it holds carry
over the steps that do not compute them.

Angles are in degrees and ``state`` in the legacy CF2 frame (pitch inverted); the gyro is
turned into that frame here (``-gyro.y``) as the firmware does, and the yaw output negated.
"""

from __future__ import annotations

from operator import attrgetter

import numpy as np

from nanoflie.firmware.cf2.attitude import ATTITUDE_RATE, AttitudeController
from nanoflie.firmware.cf2.filters import (
    M_PI_F,
    ONE,
    TWO,
    ZERO,
    F,
    atan2f,
)
from nanoflie.firmware.cf2.guard import wrap_deg
from nanoflie.firmware.cf2.position import POSITION_RATE, PositionController
from nanoflie.firmware.cf2.types import (
    Attitude,
    Control,
    FirmwareVariable,
    Quaternion,
    SensorData,
    Setpoint,
    StabMode,
    State,
)

RATE_MAIN_LOOP = 1000
ATTITUDE_UPDATE_DT = F(1.0) / F(ATTITUDE_RATE)

_180 = F(180.0)
_DEG_PER_RAD = _180 / M_PI_F
_RAD_PER_DEG = M_PI_F / _180


def rate_do_execute(rate_hz: int, tick: int) -> bool:
    """``RATE_DO_EXECUTE``: whether a ``rate_hz`` task runs on firmware step ``tick``."""
    return tick % (RATE_MAIN_LOOP // rate_hz) == 0


def cap_angle(angle: np.float32) -> np.float32:
    """``capAngle``: wrap degrees into [-180, 180], without the C loop that never ends for
    infinity or a float32 beyond 2**33 (:func:`~nanoflie.firmware.cf2.guard.wrap_deg`)."""
    if -_180 <= angle <= _180:
        return angle
    return wrap_deg(angle)


def quat_to_yaw_deg(q: Quaternion) -> np.float32:
    """The yaw of ``quat2rpy`` (math3d.h) in degrees."""
    x, y, z, w = F(q.x), F(q.y), F(q.z), F(q.w)
    yaw = atan2f(TWO * (w * z + x * y), ONE - TWO * (y * y + z * z))
    return _DEG_PER_RAD * yaw


def _mode_key(sp: Setpoint) -> tuple[int, ...]:
    m = sp.mode
    return (int(m.x), int(m.y), int(m.z), int(m.roll), int(m.pitch), int(m.yaw), int(m.quat))


class ControllerPid:
    """The PID controller's module state; :meth:`update` is ``controllerPid``."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Back to a freshly booted firmware after ``controllerPidInit``: gains and limits
        to their defaults, all state zero. The :meth:`variables` stay valid."""
        self.attitude = AttitudeController()
        self.position = PositionController()
        self.attitude_desired = Attitude(ZERO, ZERO, ZERO)
        self.rate_desired = Attitude(ZERO, ZERO, ZERO)
        self.actuator_thrust = ZERO
        self.cmd_thrust = self.cmd_roll = self.cmd_pitch = self.cmd_yaw = ZERO
        self.r_roll = self.r_pitch = self.r_yaw = self.accelz = ZERO
        self._previous_mode: tuple[int, ...] = (0,) * 7  # zero-init: a reset on first use
        self.init()

    def init(self) -> None:
        """``controllerPidInit`` (what a switch to this controller runs): the attitude PIDs
        are set up only the first time, the position PIDs' state and filters every time."""
        self.attitude.init(ATTITUDE_UPDATE_DT)
        self.position.init()

    def _reinitialize(self, state: State) -> None:
        """``controllerPidReinitialize``: reset every PID to the current state."""
        p = state.position
        self.position.reset_all_pid(p.x, p.y, p.z)
        self.position.reset_all_filters()
        a = state.attitude
        self.attitude.reset_all_pid(a.roll, a.pitch, a.yaw)
        self.attitude_desired.roll = F(a.roll)
        self.attitude_desired.pitch = F(a.pitch)

    def _update_yaw_setpoint(self, setpoint: Setpoint, state: State) -> None:
        desired = self.attitude_desired
        if setpoint.mode.yaw == StabMode.VELOCITY:
            rate = F(setpoint.attitude_rate.yaw)
            desired.yaw = cap_angle(desired.yaw + rate * ATTITUDE_UPDATE_DT)
            max_delta = self.attitude.yaw_max_delta
            if max_delta != ZERO:
                yaw = F(state.attitude.yaw)
                delta = cap_angle(desired.yaw - yaw)
                if delta > max_delta:
                    desired.yaw = yaw + max_delta
                elif delta < -max_delta:
                    desired.yaw = yaw - max_delta
        elif setpoint.mode.yaw == StabMode.ABS:
            desired.yaw = F(setpoint.attitude.yaw)
        elif setpoint.mode.quat == StabMode.ABS:
            desired.yaw = quat_to_yaw_deg(setpoint.attitude_quaternion)
        desired.yaw = cap_angle(desired.yaw)

    def _attitude_step(
        self, control: Control, setpoint: Setpoint, sensors: SensorData, state: State
    ) -> None:
        desired, rate = self.attitude_desired, self.rate_desired
        if setpoint.mode.z == StabMode.DISABLE:
            self.actuator_thrust = F(setpoint.thrust)
        if setpoint.mode.x == StabMode.DISABLE or setpoint.mode.y == StabMode.DISABLE:
            desired.roll = F(setpoint.attitude.roll)
            desired.pitch = F(setpoint.attitude.pitch)
        a = state.attitude
        rate.roll, rate.pitch, rate.yaw = self.attitude.correct_attitude_pid(
            F(a.roll), F(a.pitch), F(a.yaw), desired.roll, desired.pitch, desired.yaw
        )
        if setpoint.mode.roll == StabMode.VELOCITY:
            rate.roll = F(setpoint.attitude_rate.roll)
        if setpoint.mode.pitch == StabMode.VELOCITY:
            rate.pitch = F(setpoint.attitude_rate.pitch)
        gx, gy, gz = F(sensors.gyro.x), F(sensors.gyro.y), F(sensors.gyro.z)
        self.attitude.correct_rate_pid(gx, -gy, gz, rate.roll, rate.pitch, rate.yaw)
        control.roll, control.pitch, yaw = self.attitude.actuator_output()
        control.yaw = -yaw
        self.cmd_thrust = F(control.thrust)
        self.cmd_roll, self.cmd_pitch = F(control.roll), F(control.pitch)
        self.cmd_yaw = F(control.yaw)
        self.r_roll = _RAD_PER_DEG * gx
        self.r_pitch = -(_RAD_PER_DEG * gy)
        self.r_yaw = _RAD_PER_DEG * gz
        self.accelz = F(sensors.acc.z)

    def update(
        self, control: Control, setpoint: Setpoint, sensors: SensorData, state: State, tick: int
    ) -> None:
        """``controllerPid`` at firmware step ``tick`` (1000 Hz steps; see the module doc)."""
        mode = _mode_key(setpoint)
        if mode != self._previous_mode:
            self._reinitialize(state)  # to prevent a control bump
        self._previous_mode = mode
        attitude_tick = rate_do_execute(ATTITUDE_RATE, tick)
        if attitude_tick:
            self._update_yaw_setpoint(setpoint, state)
        if rate_do_execute(POSITION_RATE, tick):
            self.actuator_thrust = self.position.position(self.attitude_desired, setpoint, state)
        if attitude_tick:
            self._attitude_step(control, setpoint, sensors, state)
        control.thrust = float(self.actuator_thrust)
        if self.actuator_thrust == ZERO:
            control.thrust = 0.0
            control.roll = control.pitch = control.yaw = 0
            self.cmd_thrust = self.cmd_roll = self.cmd_pitch = self.cmd_yaw = ZERO
            self._reinitialize(state)
            self.attitude_desired.yaw = F(state.attitude.yaw)  # restart yaw-rate integration

    # -- LOG and PARAM declarations ------------------------------------------------------------
    def variables(self) -> tuple[list[FirmwareVariable], list[FirmwareVariable]]:
        """(log, params) of the groups ``controller_pid.c`` and the PID modules declare:
        LOG ``pid_attitude``, ``pid_rate``, ``controller``, ``posCtl``; PARAM ``pid_attitude``,
        ``pid_rate``, ``velCtlPid``, ``posCtlPid`` (all persistent). ``ctrltarget`` is
        declared by ``stabilizer.c``, not here."""
        return _log_variables(self), _param_variables(self)


# The firmware declares these params without range checks; the bounds below are the C
# types' (a finite float32, a uint16, an int8), which is all the real firmware enforces.
_FLT_MAX = 3.4028234663852886e38
_PID_AXES = ("roll", "pitch", "yaw")
_PID_OUTS = ("outP", "outI", "outD", "outFF")
_GAINS = ("kp", "ki", "kd", "kff")


def _log(name: str, c: ControllerPid, path: str) -> FirmwareVariable:
    get = attrgetter(path)  # resolved on each read, so a reset() leaves it valid
    return FirmwareVariable(name, "float", lambda: float(get(c)))


def _param(name: str, c: ControllerPid, path: str, ctype: str = "float") -> FirmwareVariable:
    get = attrgetter(path)
    owner_path, _, attr = path.rpartition(".")
    owner = attrgetter(owner_path)
    if ctype == "float":

        def put(v: float) -> None:
            setattr(owner(c), attr, F(v))

        lo, hi = -_FLT_MAX, _FLT_MAX
    else:

        def put(v: float) -> None:
            setattr(owner(c), attr, int(v))

        lo, hi = (0, 65535) if ctype == "uint16_t" else (-128, 127)
    return FirmwareVariable(name, ctype, lambda: float(get(c)), put, lo, hi, persistent=True)


def _log_variables(c: ControllerPid) -> list[FirmwareVariable]:
    out: list[FirmwareVariable] = []
    for group, suffix in (("pid_attitude", ""), ("pid_rate", "_rate")):
        for axis in _PID_AXES:
            out += [
                _log(f"{group}.{axis}_{o}", c, f"attitude.pid_{axis}{suffix}.{o}")
                for o in _PID_OUTS
            ]
    own = (
        ("cmd_thrust", "cmd_thrust"),
        ("cmd_roll", "cmd_roll"),
        ("cmd_pitch", "cmd_pitch"),
        ("cmd_yaw", "cmd_yaw"),
        ("r_roll", "r_roll"),
        ("r_pitch", "r_pitch"),
        ("r_yaw", "r_yaw"),
        ("accelz", "accelz"),
        ("actuatorThrust", "actuator_thrust"),
    )
    out += [_log(f"controller.{n}", c, a) for n, a in own]
    out += [_log(f"controller.{n}", c, f"attitude_desired.{n}") for n in _PID_AXES]
    out += [_log(f"controller.{n}Rate", c, f"rate_desired.{n}") for n in _PID_AXES]
    axes = ("VX", "VY", "VZ", "X", "Y", "Z")
    out += [_log(f"posCtl.target{n}", c, f"position.pid{n}.pid.desired") for n in axes]
    out += [
        _log(f"posCtl.body{n}", c, f"position.state_body_{n.lower()}")
        for n in ("VX", "VY", "X", "Y")
    ]
    for n in axes[3:] + axes[:3]:
        out += [
            _log(f"posCtl.{n}{s}", c, f"position.pid{n}.pid.{o}")
            for s, o in zip(("p", "i", "d", "ff"), _PID_OUTS, strict=True)
        ]
    return out


def _param_variables(c: ControllerPid) -> list[FirmwareVariable]:
    out: list[FirmwareVariable] = []
    for axis in _PID_AXES:
        out += [_param(f"pid_attitude.{axis}_{g}", c, f"attitude.pid_{axis}.{g}") for g in _GAINS]
    out += [
        _param("pid_attitude.yawMaxDelta", c, "attitude.yaw_max_delta"),
        _param("pid_attitude.attFiltEn", c, "attitude.att_filt_enable", "int8_t"),
        _param("pid_attitude.attFiltCut", c, "attitude.att_filt_cutoff"),
    ]
    for axis in _PID_AXES:
        out += [_param(f"pid_rate.{axis}_{g}", c, f"attitude.pid_{axis}_rate.{g}") for g in _GAINS]
    out += [_param("pid_rate.rateFiltEn", c, "attitude.rate_filt_enable", "int8_t")]
    out += [_param(f"pid_rate.om{a}FiltCut", c, f"attitude.om{a}_filt_cutoff") for a in "xyz"]
    for a in ("vx", "vy", "vz"):
        out += [
            _param(f"velCtlPid.{a}{s}", c, f"position.pid{a.upper()}.pid.{g}")
            for s, g in zip(("Kp", "Ki", "Kd", "KFF"), _GAINS, strict=True)
        ]
    for a in ("x", "y", "z"):
        out += [
            _param(f"posCtlPid.{a}{s}", c, f"position.pid{a.upper()}.pid.{g}")
            for s, g in zip(("Kp", "Ki", "Kd", "Kff"), _GAINS, strict=True)
        ]
    out += [
        _param("posCtlPid.thrustBase", c, "position.thrustBase", "uint16_t"),
        _param("posCtlPid.thrustMin", c, "position.thrustMin", "uint16_t"),
    ]
    out += [
        _param(f"posCtlPid.{n}", c, f"position.{n}")
        for n in ("rLimit", "pLimit", "xVelMax", "yVelMax", "zVelMax")
    ]
    return out
