"""The sensor-side log and param groups of a Crazyflie 2.x, as the firmware declares them.

The onboard stack (:class:`~nanoflie.firmware.cf2.stack.Cf2Stack`) declares the
variables of the estimator, the controllers, the commanders and the supervisor. The groups
here belong to the drivers and the platform: ``acc``, ``gyro``, ``baro`` and ``motor`` read
the simulated vehicle; ``pm`` its battery; ``range`` and ``health`` are the values of a
Crazyflie without a ranging deck that has run no test (zeros); ``deck`` has every deck
driver's ``bc*`` flag of the default ``cf2`` build, all 0 (no deck attached); ``firmware``
the revision of the firmware tag the stack was written from; ``system``, ``cpu``,
``imu_sensors`` what a healthy CF2.1 reports. Names, types, flags and defaults are the
firmware's (``stabilizer.c``, ``motors.c``, ``pm_stm32f4.c``, ``range.c``, ``health.c``,
``system.c``, ``sysload.c``, ``storage.c``, ``sensors_bmi088_bmp3xx.c``, the deck drivers
and ``version.vtpl``). A name the stack declares itself wins over the one here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

# The deck drivers in the default cf2 build (Kconfig "default y", plus the Z-ranger v1 that
# the Flow deck selects), each declaring ``deck.bc<Name>`` (PARAM_UINT8 | PARAM_RONLY).
DECK_FLAGS = (
    "bcActiveMarker", "bcAI", "bcBuzzer", "bcFlow", "bcFlow2", "bcZRanger", "bcZRanger2",
    "bcLedRing", "bcLighthouse4", "bcDWM1000", "bcLoco", "bcMultiranger", "bcOA", "bcUSD",
    "bcColorLedBot", "bcColorLedTop", "bcCam", "bcCamLink",
)
# bitcraze/crazyflie-firmware tag 2026.08, commit 2a18fc299d7b...: revision0 is the first 8
# hex digits, revision1 the next 4 (tools/make/versionTemplate.py).
FIRMWARE_REVISION0 = 0x2A18FC29
FIRMWARE_REVISION1 = 0x9D7B
BAT_LOW_VOLTAGE, BAT_CRITICAL_LOW_VOLTAGE = 3.2, 3.0  # platform_defaults_cf2.h
HEALTH_PROP_THRESHOLD, HEALTH_PROP_THRESHOLD_LOW = 0.0, 0.01  # platform_defaults.h
CPU_FLASH_KB = 1024
CPU_ID = (0x00470032, 0x3436510B, 0x34353538)  # a plausible STM32F405 unique id
# Params whose write starts something the simulation does not run: the value is kept and
# the console says so, where the firmware would start the test or print the report.
NOT_SIMULATED = ("system.taskDump", "system.storageStats", "health.startPropTest",
                 "health.startBatTest")


class Var(NamedTuple):
    """A variable spec: ``get`` None for a stored param, ``writable`` False for PARAM_RONLY."""

    name: str
    ctype: str
    get: Callable[[], float] | None = None
    default: float = 0.0
    writable: bool = True
    persistent: bool = False
    lo: float = float("-inf")
    hi: float = float("inf")


def deck_params() -> list[Var]:
    return [Var(f"deck.{flag}", "uint8_t", default=0.0, writable=False) for flag in DECK_FLAGS]


def _zero() -> float:
    return 0.0


def sensor_logs(acc: Callable[[int], float], gyro: Callable[[int], float],
                baro: Sequence[Callable[[], float]], motor: Callable[[int], float],
                battery: Sequence[Callable[[], float]]) -> list[Var]:
    """Log groups of the drivers: ``baro`` is (asl, temp, pressure hPa), ``battery`` is
    (vbat V, state, level %)."""
    vbat, state, level = battery
    out = [Var(f"acc.{a}", "float", lambda i=i: acc(i)) for i, a in enumerate("xyz")]
    out += [Var(f"gyro.{a}", "float", lambda i=i: gyro(i)) for i, a in enumerate("xyz")]
    out += [Var(f"baro.{n}", "float", g) for n, g in zip(("asl", "temp", "pressure"), baro,
                                                          strict=True)]
    out += [Var(f"motor.m{i + 1}", "uint16_t", lambda i=i: motor(i)) for i in range(4)]
    out += [
        Var("pm.vbat", "float", vbat),
        Var("pm.vbatMV", "uint16_t", lambda: vbat() * 1000.0),
        Var("pm.extVbat", "float", _zero), Var("pm.extVbatMV", "uint16_t", _zero),
        Var("pm.extCurr", "float", _zero), Var("pm.chargeCurrent", "float", _zero),
        Var("pm.state", "int8_t", state), Var("pm.batteryLevel", "uint8_t", level),
        Var("pm.temp", "float", _zero),
    ]
    out += [Var(f"range.{n}", "uint16_t", _zero)
            for n in ("front", "back", "up", "left", "right", "zrange")]
    for m in range(1, 5):
        out += [Var(f"health.motorVarXM{m}", "float", _zero),
                Var(f"health.motorVarYM{m}", "float", _zero)]
    out += [Var("health.motorPass", "uint8_t", _zero), Var("health.batterySag", "float", _zero),
            Var("health.batteryPass", "uint8_t", _zero),
            Var("health.motorTestCount", "uint16_t", _zero)]
    return out


def platform_params() -> list[Var]:
    """Param groups of the drivers and the platform (stored values)."""
    ro = {"writable": False}
    out = deck_params()
    out += [
        Var("firmware.revision0", "uint32_t", default=FIRMWARE_REVISION0, **ro),
        Var("firmware.revision1", "uint16_t", default=FIRMWARE_REVISION1, **ro),
        Var("firmware.modified", "uint8_t", default=0, **ro),
        Var("system.selftestPassed", "int8_t", default=1, **ro),
        Var("system.assertInfo", "uint8_t"), Var("system.testLogParam", "uint8_t"),
        Var("system.taskDump", "uint8_t"), Var("system.storageStats", "uint8_t"),
        Var("system.storageReformat", "uint8_t"),
        Var("cpu.flash", "uint16_t", default=CPU_FLASH_KB, **ro),
        *(Var(f"cpu.id{i}", "uint32_t", default=v, **ro) for i, v in enumerate(CPU_ID)),
        Var("imu_sensors.BMP3XX", "uint8_t", default=1, **ro),
        *(Var(f"imu_sensors.{n}", "float", persistent=True)
          for n in ("imuPhi", "imuTheta", "imuPsi")),
        Var("pm.lowVoltage", "float", default=BAT_LOW_VOLTAGE, persistent=True),
        Var("pm.criticalLowVoltage", "float", default=BAT_CRITICAL_LOW_VOLTAGE,
            persistent=True),
        Var("health.startPropTest", "uint8_t"), Var("health.startBatTest", "uint8_t"),
        Var("health.propTestThreshold", "float", default=HEALTH_PROP_THRESHOLD,
            persistent=True),
        Var("health.propTestThresholdL", "float", default=HEALTH_PROP_THRESHOLD_LOW,
            persistent=True),
        Var("health.propTestPWMRatio", "uint16_t", persistent=True),
        Var("health.batTestPWMRatio", "uint16_t", persistent=True),
    ]
    return out


def merge(primary: Sequence, extra: Sequence[Var]) -> list[Var]:
    """``extra`` specs whose names ``primary`` (objects with a ``name``) does not have."""
    taken = {v.name for v in primary}
    return [v for v in extra if v.name not in taken]
