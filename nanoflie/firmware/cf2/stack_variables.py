"""The log and param variables of the stack's modules, as the firmware declares them.

Groups (in this order in the TOC): LOG ``stabilizer``, ``ctrltarget``, ``ctrltargetZ``,
``controller.ctr_yaw``, ``stateEstimate``, ``stateEstimateZ``, ``motor`` (the requested,
battery-compensated counts ``m1req``..``m4req``; the PWMs ``motor.m1``.. come from the motor
driver on the CRTP side), ``baro`` (the driver's latest reading, as the estimator got it),
``kalman``, ``supervisor``, ``sys``, ``locSrv``, ``ext_pos``,
``posEstAlt``, ``sensfusion6``, then ``controllerPid``'s groups; PARAM ``stabilizer``,
``commander``, ``flightmode``, ``hlCommander``, ``kalman``, ``locSrv``, ``supervisor``,
``powerDist``, ``sensfusion6``, ``posEstAlt``, then ``controllerPid``'s.
Every getter reads through the stack, so a reset (``kalman.resetEstimation``, an estimator
switch) leaves the variables valid.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from nanoflie.firmware.cf2.types import Control, FirmwareVariable, SensorData, Setpoint, State

if TYPE_CHECKING:
    from nanoflie.firmware.cf2.commander import Commander, RpytDecoder
    from nanoflie.firmware.cf2.complementary import ComplementaryEstimator
    from nanoflie.firmware.cf2.controller import ControllerPid
    from nanoflie.firmware.cf2.hl_commander import HighLevelCommander
    from nanoflie.firmware.cf2.kalman import KalmanEstimator
    from nanoflie.firmware.cf2.supervisor import Supervisor


class StackParts(Protocol):
    """What the variable table reads: the stack's modules and its shared state
    (:class:`~nanoflie.firmware.cf2.stack.Cf2Stack` is one)."""

    state: State
    sensors: SensorData
    setpoint: Setpoint
    control: Control
    supervisor: Supervisor
    kalman: KalmanEstimator
    complementary: ComplementaryEstimator
    controller: ControllerPid
    commander: Commander
    rpyt: RpytDecoder
    hl: HighLevelCommander
    started: bool
    motor_req: tuple[int, int, int, int]
    ext_tick_ms: int
    ext_pose: list[float]
    ext_pos: list[float]
    estimator: int
    controller_param: int

_U8 = (0, 255)
_U16 = (0, 65535)
_FLT = 3.4028234663852886e38
_KALMAN_STATES = ("X", "Y", "Z", "PX", "PY", "PZ", "D0", "D1", "D2")


def _log(name: str, get: Callable[[], float], ctype: str = "float") -> FirmwareVariable:
    return FirmwareVariable(name, ctype, get)


def _param(
    name: str,
    obj_get: Callable[[], object],
    attr: str,
    ctype: str = "float",
    persistent: bool = False,
    cast: Callable[[float], object] = float,
) -> FirmwareVariable:
    lo, hi = {"uint8_t": _U8, "uint16_t": _U16, "uint32_t": (0, 4294967295)}.get(
        ctype, (-_FLT, _FLT)
    )
    if ctype != "float":
        cast = int

    def put(v: float) -> None:
        setattr(obj_get(), attr, cast(v))

    return FirmwareVariable(
        name, ctype, lambda: float(getattr(obj_get(), attr)), put, lo, hi, persistent
    )


def quatcompress(x: float, y: float, z: float, w: float) -> int:
    """``quatcompress`` (quatcompress.h): the three smallest components, 10 bits each."""
    q = (x, y, z, w)
    i_largest = max(range(4), key=lambda i: (abs(q[i]), -i))
    negate = q[i_largest] < 0
    comp = i_largest
    for i in range(4):
        if i != i_largest:
            negbit = (q[i] < 0) ^ negate
            mag = int(511 * (abs(q[i]) / math.sqrt(0.5)) + 0.5)
            comp = (comp << 10) | (int(negbit) << 9) | mag
    return comp & 0xFFFFFFFF


def _stabilizer_logs(s: StackParts) -> list[FirmwareVariable]:
    """``stabilizer``, ``ctrltarget``, ``ctrltargetZ`` and ``controller.ctr_yaw``."""
    sp = lambda: s.setpoint  # noqa: E731
    out = [
        _log(f"stabilizer.{a}", lambda a=a: getattr(s.state.attitude, a))
        for a in ("roll", "pitch", "yaw")
    ]
    out += [
        _log("stabilizer.thrust", lambda: s.control.thrust),
        _log("stabilizer.rtStab", lambda: 500.0 if s.started else 0.0),
        _log("stabilizer.intToOut", lambda: 0.0, "uint32_t"),
    ]
    for v in ("position", "velocity", "acceleration"):
        out += [
            _log(
                f"ctrltarget.{('' if v == 'position' else v[0])}{a}",
                lambda v=v, a=a: getattr(getattr(sp(), v), a),
            )
            for a in "xyz"
        ]
    out += [
        _log("ctrltarget.roll", lambda: sp().attitude.roll),
        _log("ctrltarget.pitch", lambda: sp().attitude.pitch),
        _log("ctrltarget.yaw", lambda: sp().attitude_rate.yaw),
        _log("ctrltarget.thrust", lambda: sp().thrust),
    ]
    out += [
        _log(f"ctrltarget.mode_{m}", lambda m=m: int(getattr(sp().mode, m)), "uint8_t")
        for m in ("x", "y", "z", "roll", "pitch", "yaw", "quat")
    ]
    for v, pre in (("position", ""), ("velocity", "v"), ("acceleration", "a")):
        out += [
            _log(
                f"ctrltargetZ.{pre}{a}",
                lambda v=v, a=a: getattr(getattr(sp(), v), a) * 1000.0,
                "int16_t",
            )
            for a in "xyz"
        ]
    out.append(_log("controller.ctr_yaw", lambda: s.control.yaw, "int16_t"))
    return out


def _estimate_logs(s: StackParts) -> list[FirmwareVariable]:
    """``stateEstimate``."""
    st = lambda: s.state  # noqa: E731
    out: list[FirmwareVariable] = []
    for v, pre in (("position", ""), ("velocity", "v"), ("acc", "a")):
        out += [
            _log(f"stateEstimate.{pre}{a}", lambda v=v, a=a: getattr(getattr(st(), v), a))
            for a in "xyz"
        ]
    out += [
        _log(f"stateEstimate.{a}", lambda a=a: getattr(s.state.attitude, a))
        for a in ("roll", "pitch", "yaw")
    ]
    out += [
        _log(f"stateEstimate.q{a}", lambda a=a: getattr(s.state.attitude_quaternion, a))
        for a in "xyzw"
    ]
    return out


def _logs(s: StackParts) -> list[FirmwareVariable]:
    out = _stabilizer_logs(s) + _estimate_logs(s)
    out += _state_z(s)
    out += [_log(f"motor.m{i + 1}req", lambda i=i: s.motor_req[i], "int32_t") for i in range(4)]
    out += [  # stabilizer.c's baro group: the driver's latest reading
        _log("baro.asl", lambda: s.sensors.baro_asl),
        _log("baro.temp", lambda: s.sensors.baro_temperature),
        _log("baro.pressure", lambda: s.sensors.baro_pressure),
    ]
    out += _kalman_logs(s)
    sup = s.supervisor
    out += [
        _log("supervisor.info", lambda: sup.info, "uint16_t"),
        _log("supervisor.accNorm", lambda: sup.acc_norm),
        _log("sys.canfly", lambda: float(sup.can_fly), "uint8_t"),
        _log("sys.isFlying", lambda: float(sup.is_flying), "uint8_t"),
        _log("sys.isTumbled", lambda: float(sup.is_tumbled), "uint8_t"),
    ]
    out += [
        _log(f"locSrv.{n}", lambda i=i: s.ext_pose[i])
        for i, n in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw"))
    ]
    out.append(_log("locSrvZ.tick", lambda: s.ext_tick_ms & 0xFFFF, "uint16_t"))
    out += [_log(f"ext_pos.{n}", lambda i=i: s.ext_pos[i]) for i, n in enumerate("XYZ")]
    c = s.complementary
    out += [
        _log("posEstAlt.estimatedZ", lambda: c.estimated_z),
        _log("posEstAlt.estVZ", lambda: c.estimated_vz),
        _log("posEstAlt.velocityZ", lambda: c.velocity_z),
    ]
    out += [
        _log(f"sensfusion6.{n}", lambda i=i: c.grav[i])
        for i, n in enumerate(("gravityX", "gravityY", "gravityZ"))
    ]
    out += [
        _log("sensfusion6.accZbase", lambda: c.base_zacc),
        _log("sensfusion6.isCalibrated", lambda: float(c.is_calibrated), "uint8_t"),
    ]
    return out


def _state_z(s: StackParts) -> list[FirmwareVariable]:
    st = lambda: s.state  # noqa: E731
    out = []
    for v, pre in (("position", ""), ("velocity", "v")):
        out += [
            _log(
                f"stateEstimateZ.{pre}{a}",
                lambda v=v, a=a: getattr(getattr(st(), v), a) * 1000.0,
                "int16_t",
            )
            for a in "xyz"
        ]
    out += [
        _log(f"stateEstimateZ.a{a}", lambda a=a: getattr(st().acc, a) * 9810.0, "int16_t")
        for a in "xy"
    ]
    out.append(_log("stateEstimateZ.az", lambda: (st().acc.z + 1.0) * 9810.0, "int16_t"))
    out.append(
        _log(
            "stateEstimateZ.quat",
            lambda: float(
                quatcompress(
                    st().attitude_quaternion.x,
                    st().attitude_quaternion.y,
                    st().attitude_quaternion.z,
                    st().attitude_quaternion.w,
                )
            ),
            "uint32_t",
        )
    )
    k = math.pi * 1000.0 / 180.0
    g = lambda: s.sensors.gyro  # noqa: E731
    out += [
        _log("stateEstimateZ.rateRoll", lambda: g().x * k, "int16_t"),
        _log("stateEstimateZ.ratePitch", lambda: -g().y * k, "int16_t"),
        _log("stateEstimateZ.rateYaw", lambda: g().z * k, "int16_t"),
    ]
    return out


def _kalman_logs(s: StackParts) -> list[FirmwareVariable]:
    core = lambda: s.kalman.core  # noqa: E731
    out = [
        _log(f"kalman.state{n}", lambda i=i: float(core().S[i]))
        for i, n in enumerate(_KALMAN_STATES)
    ]
    out += [
        _log(f"kalman.var{n}", lambda i=i: float(core().P[i, i]))
        for i, n in enumerate(_KALMAN_STATES)
    ]
    out += [_log(f"kalman.q{i}", lambda i=i: float(core().q[i])) for i in range(4)]
    on = lambda: 1.0 if s.estimator == 2 else 0.0  # noqa: E731
    out += [
        _log("kalman.rtUpdate", lambda: 500.0 * on()),
        _log("kalman.rtPred", lambda: 100.0 * on()),
        _log("kalman.rtFinal", lambda: 500.0 * on()),
    ]
    return out


def _commander_params(s: StackParts) -> list[FirmwareVariable]:
    """``stabilizer``, ``commander``, ``flightmode``, ``hlCommander``."""
    me = lambda: s  # noqa: E731
    out = [
        _param("stabilizer.estimator", me, "estimator_param", "uint8_t"),
        FirmwareVariable(
            "stabilizer.controller",
            "uint8_t",
            lambda: float(s.controller_param),
            lambda v: setattr(s, "controller_param", int(v)),
            0,
            1,
        ),
        _param("stabilizer.stop", lambda: s.supervisor, "param_emergency_stop", "uint8_t"),
        _param("commander.enHighLevel", lambda: s.commander, "enable_high_level", "uint8_t"),
    ]
    fm = lambda: s.rpyt.params  # noqa: E731
    out += [
        _param(f"flightmode.{n}", fm, n, "uint8_t")
        for n in (
            "althold",
            "poshold",
            "posSet",
            "yawMode",
            "stabModeRoll",
            "stabModePitch",
            "stabModeYaw",
        )
    ]
    hl = lambda: s.hl  # noqa: E731
    out += [
        _param("hlCommander.vtoff", hl, "takeoff_velocity"),
        _param("hlCommander.vland", hl, "landing_velocity"),
        _param("hlCommander.groupmask", hl, "group_mask", "uint8_t"),
    ]
    return out


def _kalman_params(s: StackParts) -> list[FirmwareVariable]:
    """``kalman`` and ``locSrv``."""
    me = lambda: s  # noqa: E731
    kf = lambda: s.kalman  # noqa: E731
    out = [
        _param(f"kalman.{n}", kf, a, "uint8_t")
        for n, a in (
            ("resetEstimation", "reset_estimation"),
            ("robustTdoa", "robust_tdoa"),
            ("robustTwr", "robust_twr"),
        )
    ]
    kp = lambda: s.kalman.params  # noqa: E731
    persistent = (
        ("pNAcc_xy", "procNoiseAcc_xy"),
        ("pNAcc_z", "procNoiseAcc_z"),
        ("pNVel", "procNoiseVel"),
        ("pNPos", "procNoisePos"),
        ("pNAtt", "procNoiseAtt"),
        ("mNBaro", "measNoiseBaro"),
        ("mNGyro_rollpitch", "measNoiseGyro_rollpitch"),
        ("mNGyro_yaw", "measNoiseGyro_yaw"),
    )
    out += [_param(f"kalman.{n}", kp, a, persistent=True) for n, a in persistent]
    out += [
        _param(f"kalman.{n}", kp, n) for n in ("initialX", "initialY", "initialZ", "initialYaw")
    ]
    out += [
        _param(f"kalman.{n}", kp, n, persistent=True)
        for n in ("dragB_x", "dragB_y", "dragB_z", "cop_x", "cop_y", "cop_z")
    ]
    out += [
        _param("kalman.maxPos", kf, "max_position"),
        _param("kalman.maxVel", kf, "max_velocity"),
        _param("locSrv.extPosStdDev", me, "ext_pos_std"),
        _param("locSrv.extQuatStdDev", me, "ext_quat_std"),
    ]
    return out


def _params(s: StackParts) -> list[FirmwareVariable]:
    me = lambda: s  # noqa: E731
    out = _commander_params(s) + _kalman_params(s)
    sup = lambda: s.supervisor  # noqa: E731
    out += [
        _param("supervisor.infdmp", sup, "info_dump", "uint8_t"),
        _param("supervisor.prefltTimeout", sup, "preflight_timeout_ms", "uint16_t", True),
        _param("supervisor.landedTimeout", sup, "landing_timeout_ms", "uint16_t", True),
        _param("supervisor.tmblChckEn", sup, "tumble_check_enabled", "uint8_t", True),
        _param("supervisor.spinupTimeout", sup, "spinup_timeout_ms", "uint16_t", True),
        _param("supervisor.crashDetectGs", sup, "crash_detect_gs", persistent=True),
        _param("powerDist.idleThrust", me, "idle_thrust_param", "uint32_t", True),
    ]
    c = lambda: s.complementary  # noqa: E731
    out += [
        _param("sensfusion6.kp", c, "two_kp", persistent=True),
        _param("sensfusion6.ki", c, "two_ki", persistent=True),
        _param("sensfusion6.baseZacc", c, "base_zacc"),
    ]
    out += [
        _param("posEstAlt.estAlphaAsl", c, "est_alpha_asl", persistent=True),
        _param("posEstAlt.estAlphaZr", c, "est_alpha_zrange", persistent=True),
        _param("posEstAlt.velFactor", c, "velocity_factor", persistent=True),
        _param("posEstAlt.velZAlpha", c, "vel_z_alpha", persistent=True),
        _param("posEstAlt.vAccDeadband", c, "vacc_deadband", persistent=True),
    ]
    return out


def stack_variables(s: StackParts) -> tuple[list[FirmwareVariable], list[FirmwareVariable]]:
    """(logs, params) of the stack and of ``controllerPid``."""
    clog, cparam = s.controller.variables()
    return _logs(s) + clog, _params(s) + cparam
