"""The real :class:`~nanoflie.crtp.bridge.FirmwareBridge`: the CRTP peer wired to a live
:class:`~nanoflie.sim.crazyflie.SimCrazyflie`.

Log variables read the simulated firmware's state as the Crazyflie firmware logs it:
``stabilizer.roll/pitch/yaw`` from the onboard fusion (pitch legacy-inverted, +nose up),
``stabilizer.thrust`` the commanded thrust, ``gyro.*`` bias-corrected deg/s, ``acc.*`` in g,
``pm.*`` from the battery model and ``motor.m1..m4`` the PWM. ``baro.*`` comes from
``vehicle.baro_source`` when the sensors layer set one, and otherwise reads the ISA pressure
at the vehicle's true height (no noise, 20 C), so that clients that plot it see something
plausible. (A ``cf2`` vehicle's TOC is built in ``cf2_bridge``: its ``baro.*`` is the reading
the onboard stack's barometer driver made, as the firmware logs it.)

Parameters are wired to the firmware: ``pid_rate.*`` and ``pid_attitude.*`` read and replace
the controller's gains immediately; ``flightmode.*`` and ``stabilizer.estimator/controller``
are stored (the simulated firmware has one estimator and one controller). Each has a range
(``GAIN_RANGE``, ``STORED_RANGES``); the peer refuses NaN, inf and values outside it.

A vehicle flying the current firmware (``firmware: cf2``) carries its onboard stack
(:class:`~nanoflie.firmware.cf2.stack.Cf2Stack`): then the TOCs are the stack's variables
plus the driver and platform groups of :mod:`~nanoflie.crtp.sensor_vars`, the bridge's
``cf2`` attribute is the stack's CRTP surface (:class:`~nanoflie.crtp.cf2_bridge.LockedCf2`),
RPYT setpoints go to the stack, and log stamps are the simulated time. Both firmwares carry
the ``deck`` group (every flag 0), which cfclient reads on connect.

Threading: the peer calls the bridge from its own thread, and the stepping loop advances the
vehicle from another. Every access to the vehicle holds :attr:`SimFirmwareBridge.lock`; the
stepping loop must hold the same lock around ``step_until``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from nanoflie.core.messages import Baro
from nanoflie.crtp import sensor_vars as sv
from nanoflie.crtp.bridge import LogVariable, Parameter
from nanoflie.crtp.cf2_bridge import (
    LockedCf2,
    console_for_untested,
    find_stack,
    firmware_param,
    stored_param,
    to_log,
)
from nanoflie.sim.crazyflie import SimCrazyflie

# ISA barometric formula, as the firmware's ``pressureToAltitude`` (thesis eq. 6.8).
SEA_LEVEL_HPA = 1013.25
ISA_EXPONENT = 0.190263
ISA_SCALE_M = 44330.76923
STATIC_BARO_TEMP_C = 20.0

PID_AXES = ("roll", "pitch", "yaw")
PID_TERMS = ("kp", "ki", "kd")
PID_GROUPS = {"pid_rate": "rate", "pid_attitude": "att"}
# The ranges a write must respect (the peer refuses others with an error). Gains are
# non-negative; no stock firmware gain exceeds 500 (pid_rate.roll_ki), and 1e4 leaves room
# for tuning while refusing absurd values such as 1e38.
GAIN_RANGE = (0.0, 1e4)
STORED_RANGES = {
    "flightmode.stabModeRoll": (0, 1),  # 0 rate, 1 angle
    "flightmode.stabModePitch": (0, 1),
    "flightmode.stabModeYaw": (0, 1),
    "stabilizer.estimator": (0, 3),  # any, complementary, Kalman, UKF
    "stabilizer.controller": (0, 5),  # any, PID, Mellinger, INDI, Brescianini, Lee
}
STORED_U8 = {
    "flightmode.stabModeRoll": 1,
    "flightmode.stabModePitch": 1,
    "flightmode.stabModeYaw": 0,
    "stabilizer.estimator": 1,
    "stabilizer.controller": 1,
}


def pressure_hpa_at(asl_m: float) -> float:
    """Inverse of the firmware's pressure-to-altitude formula (ISA, 1013.25 hPa at sea level)."""
    return SEA_LEVEL_HPA * (1.0 - asl_m / ISA_SCALE_M) ** (1.0 / ISA_EXPONENT)


class SimFirmwareBridge:
    """The CRTP peer's view of a simulated Crazyflie. ``lock`` guards the vehicle."""

    def __init__(
        self,
        vehicle: SimCrazyflie,
        lock: threading.Lock | threading.RLock | None = None,
        clock: Callable[[], float] = time.monotonic,
        ground_asl_m: float = 0.0,
    ):
        self.vehicle = vehicle
        self.lock = lock if lock is not None else threading.RLock()
        self._clock = clock
        self._t0 = clock()
        self.ground_asl_m = ground_asl_m
        self.stored: dict[str, float] = dict(STORED_U8)
        self.setpoints_received = 0
        self.last_setpoint_time: float | None = None  # ``clock()`` at the newest setpoint
        self.generic_setpoints_ignored = 0
        stack = find_stack(vehicle)
        self.cf2: LockedCf2 | None = (
            None if stack is None else LockedCf2(stack, self.lock, lambda: vehicle.t))

    # -- the cf2 vehicle ---------------------------------------------------------------
    def _cf2_logs(self) -> list[LogVariable]:
        assert self.cf2 is not None
        v, lock = self.vehicle, self.lock
        with lock:
            logs, _ = self.cf2.stack.variables()
        extra = sv.sensor_logs(
            acc=lambda i: v.acc_g[i], gyro=lambda i: v.gyro_deg[i],
            baro=(lambda: self._baro().asl_m, lambda: self._baro().temperature_c,
                  lambda: self._baro().pressure_pa / 100.0),
            motor=lambda i: v.pwm[i],
            battery=(lambda: v.battery.vbat, lambda: v.battery.state,
                     lambda: v.battery.level_pct),
        )
        return [to_log(x, lock) for x in [*logs, *sv.merge(logs, extra)]]

    def _cf2_params(self) -> list[Parameter]:
        assert self.cf2 is not None
        with self.lock:
            _, params = self.cf2.stack.variables()
        hook = console_for_untested(self.cf2)
        out = [firmware_param(p, self.lock) for p in params]
        return out + [stored_param(x, self.lock, hook)
                      for x in sv.merge(params, sv.platform_params())]

    # -- FirmwareBridge ----------------------------------------------------------------
    def log_variables(self) -> Sequence[LogVariable]:
        if self.cf2 is not None:
            return self._cf2_logs()
        v = self.vehicle
        out = [
            LogVariable("stabilizer.roll", "float", self._locked(lambda: v.euler[0])),
            LogVariable("stabilizer.pitch", "float", self._locked(lambda: v.euler[1])),
            LogVariable("stabilizer.yaw", "float", self._locked(lambda: v.euler[2])),
            LogVariable("stabilizer.thrust", "float", self._locked(lambda: v.thrust_cmd)),
        ]
        for i, axis in enumerate("xyz"):
            out.append(LogVariable(f"gyro.{axis}", "float", self._locked(_item(v, "gyro_deg", i))))
        for i, axis in enumerate("xyz"):
            out.append(LogVariable(f"acc.{axis}", "float", self._locked(_item(v, "acc_g", i))))
        out += [
            LogVariable("baro.asl", "float", self._locked(lambda: self._baro().asl_m)),
            LogVariable("baro.temp", "float", self._locked(lambda: self._baro().temperature_c)),
            LogVariable(
                "baro.pressure", "float", self._locked(lambda: self._baro().pressure_pa / 100.0)
            ),
            LogVariable("pm.vbat", "float", self._locked(lambda: v.battery.vbat)),
            LogVariable("pm.state", "int8_t", self._locked(lambda: v.battery.state)),
            LogVariable("pm.batteryLevel", "uint8_t", self._locked(lambda: v.battery.level_pct)),
        ]
        for i in range(4):
            out.append(LogVariable(f"motor.m{i + 1}", "uint16_t", self._locked(_item(v, "pwm", i))))
        return out

    def parameters(self) -> Sequence[Parameter]:
        if self.cf2 is not None:
            return self._cf2_params()
        params: list[Parameter] = []
        for group, prefix in PID_GROUPS.items():
            for axis in PID_AXES:
                for term in PID_TERMS:
                    field_name = f"{prefix}_{axis}"
                    params.append(
                        Parameter(
                            f"{group}.{axis}_{term}",
                            "float",
                            self._locked(self._gain_getter(field_name, term)),
                            self._gain_setter(field_name, term),
                            *GAIN_RANGE,
                        )
                    )
        for name in self.stored:
            params.append(
                Parameter(name, "uint8_t", self._stored_getter(name), self._stored_setter(name),
                          *STORED_RANGES.get(name, (0, 255)))
            )
        no_hook = console_for_untested(None)
        return params + [stored_param(x, self.lock, no_hook) for x in sv.deck_params()]

    def on_setpoint(
        self, roll_deg: float, pitch_deg: float, yawrate_deg_s: float, thrust: int
    ) -> None:
        if self.cf2 is not None:
            self.cf2.receive_rpyt(roll_deg, pitch_deg, yawrate_deg_s, thrust)
        with self.lock:
            v = self.vehicle
            if self.cf2 is None:
                v.commander.receive_wire(v.t, roll_deg, pitch_deg, yawrate_deg_s, thrust)
            self.setpoints_received += 1
            self.last_setpoint_time = self._clock()

    def on_generic_setpoint(self, kind: int, payload: bytes) -> None:
        # The simulated firmware has no position/velocity commander: ignored (and counted).
        with self.lock:
            self.generic_setpoints_ignored += 1

    def time_ms(self) -> int:
        if self.cf2 is not None:  # the stack's uptime: the simulated time
            with self.lock:
                return round(self.vehicle.t * 1000.0)
        return int((self._clock() - self._t0) * 1000.0)

    # -- helpers -----------------------------------------------------------------------
    def _locked(self, fn: Callable[[], float]) -> Callable[[], float]:
        lock = self.lock

        def get() -> float:
            with lock:
                return float(fn())

        return get

    def _gain_getter(self, field_name: str, term: str) -> Callable[[], float]:
        ctl = self.vehicle.controller
        return lambda: getattr(getattr(ctl.profile, field_name), term)

    def _gain_setter(self, field_name: str, term: str) -> Callable[[float], None]:
        ctl = self.vehicle.controller

        def set_gain(value: float) -> None:
            if not math.isfinite(value):
                return  # the firmware would fly NaN gains; keep the old one
            with self.lock:
                gains = getattr(ctl.profile, field_name)
                ctl.set_gains(**{field_name: replace(gains, **{term: float(value)})})

        return set_gain

    def _stored_getter(self, name: str) -> Callable[[], float]:
        return lambda: self.stored[name]

    def _stored_setter(self, name: str) -> Callable[[float], None]:
        def set_value(value: float) -> None:
            with self.lock:
                self.stored[name] = float(int(value) & 0xFF)

        return set_value

    def _baro(self) -> Baro:
        v = self.vehicle
        if v.baro_source is not None:
            sample = v.baro_source(v.t)
            if isinstance(sample, Baro):
                return sample
        asl = self.ground_asl_m + float(v.truth().p_BinW[2])
        return Baro(v.t, pressure_hpa_at(asl) * 100.0, STATIC_BARO_TEMP_C, asl)


def _item(obj: object, attr: str, index: int) -> Callable[[], float]:
    return lambda: getattr(obj, attr)[index]
