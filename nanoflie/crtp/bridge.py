"""The seam between the CRTP peer and the simulated firmware.

The peer knows nothing about physics: it asks a :class:`FirmwareBridge` for the variables
it may log, the parameters it may read and write, and hands it every setpoint as it
arrived on the wire. The real bridge lives with the simulated vehicle; :class:`FakeFirmware`
here holds values in a dict and records setpoints, for tests.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from nanoflie.crtp.toc import ctype_named, split_name
from nanoflie.firmware.cf2.types import Setpoint

CTYPE_NAMES = ("float", "uint8_t", "uint16_t", "uint32_t", "int8_t", "int16_t", "int32_t")


@dataclass(frozen=True)
class LogVariable:
    name: str  # "group.name"
    ctype: str  # one of CTYPE_NAMES
    get: Callable[[], float]

    def __post_init__(self) -> None:
        split_name(self.name)
        ctype_named(self.ctype)


@dataclass(frozen=True)
class Parameter:
    """One parameter. A write outside ``[lo, hi]``, or of NaN/inf, is refused by the peer
    before ``set`` is called, as the firmware's range checks refuse it."""

    name: str
    ctype: str
    get: Callable[[], float]
    set: Callable[[float], None] | None  # None: read-only
    lo: float = -math.inf
    hi: float = math.inf
    persistent: bool = False  # PARAM_PERSISTENT: the param port's store/get state/clear apply

    def __post_init__(self) -> None:
        split_name(self.name)
        ctype_named(self.ctype)
        if not self.lo <= self.hi:
            raise ValueError(f"param {self.name}: range [{self.lo}, {self.hi}] is empty")

    def accepts(self, value: float) -> bool:
        """True if ``value`` is finite and within the range."""
        return math.isfinite(value) and self.lo <= value <= self.hi

    @property
    def read_only(self) -> bool:
        return self.set is None


@runtime_checkable
class FirmwareBridge(Protocol):
    def log_variables(self) -> Sequence[LogVariable]: ...

    def parameters(self) -> Sequence[Parameter]: ...

    def on_setpoint(
        self, roll_deg: float, pitch_deg: float, yawrate_deg_s: float, thrust: int
    ) -> None:
        """Raw values as on the wire: pitch as cflib sent it (negated). The firmware's
        commander applies the semantics (thrust lock, limits, watchdog)."""
        ...

    def on_generic_setpoint(self, kind: int, payload: bytes) -> None: ...

    def time_ms(self) -> int:
        """Firmware uptime in ms, for log timestamps."""
        ...


@runtime_checkable
class Cf2Surface(Protocol):
    """The current firmware's CRTP surface (ports 0, 4, 6, 7, 8, 9), as the CRTP layer calls it.

    A bridge offers it as its ``cf2`` attribute (``None`` or absent: the thesis-era firmware,
    which has none of it). Calls carry decoded wire values only; the bridge adds the time and
    takes its lock, as :class:`~nanoflie.firmware.cf2.stack.Cf2Stack` expects. The ``hl_*``
    calls return the firmware's error code (0 = ok), which goes back in the port-8 reply.
    Angles in degrees unless a name says ``_rad``; ``yaw_deg=None`` keeps the current yaw.
    """

    def set_setpoint(self, setpoint: Setpoint) -> None: ...

    def notify_setpoints_stop(self, remain_valid_ms: int) -> None: ...

    def hl_takeoff(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int: ...

    def hl_land(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int: ...

    def hl_takeoff_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                                 velocity_m_s: float) -> int: ...

    def hl_land_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                              velocity_m_s: float) -> int: ...

    def hl_go_to(self, x: float, y: float, z: float, yaw_deg: float, duration_s: float,
                 relative: bool, linear: bool) -> int: ...

    def hl_stop(self) -> int: ...

    def hl_spiral(self, angle_rad: float, radius0_m: float, radius_f_m: float, ascent_m: float,
                  duration_s: float, sideways: bool, clockwise: bool) -> int: ...

    def firmware_version(self) -> str:
        """The platform port's firmware version string (version command 1)."""
        ...

    def device_type_name(self) -> str:
        """The platform port's device type name (version command 2)."""
        ...

    def hl_define_trajectory(self, trajectory_id: int, kind: int, offset: int,
                             n_pieces: int) -> int: ...

    def hl_start_trajectory(self, trajectory_id: int, time_scale: float, relative: bool,
                            relative_yaw: bool, reversed_: bool) -> int: ...

    def trajectory_size(self) -> int: ...

    def trajectory_read(self, offset: int, length: int) -> bytes | None: ...

    def trajectory_write(self, offset: int, data: bytes) -> bool: ...

    def extpos(self, x: float, y: float, z: float) -> None: ...

    def extpose(self, x: float, y: float, z: float, qx: float, qy: float, qz: float,
                qw: float) -> None: ...

    def emergency_stop(self) -> None: ...

    def emergency_stop_watchdog(self) -> None: ...

    def arm(self, armed: bool) -> bool: ...

    def recover(self) -> bool: ...

    def supervisor_info(self) -> int: ...

    def take_console(self) -> str: ...


def standard_log_names() -> list[tuple[str, str]]:
    """(name, ctype) of the log variables a client such as cfclient expects (docs/facts.md)."""
    names: list[tuple[str, str]] = [(f"stabilizer.{a}", "float") for a in ("roll", "pitch", "yaw")]
    names.append(("stabilizer.thrust", "float"))
    names += [(f"gyro.{a}", "float") for a in "xyz"]
    names += [(f"acc.{a}", "float") for a in "xyz"]
    names += [("baro.asl", "float"), ("baro.temp", "float"), ("baro.pressure", "float")]
    names += [("pm.vbat", "float"), ("pm.state", "int8_t"), ("pm.batteryLevel", "uint8_t")]
    names += [(f"motor.m{i}", "uint16_t") for i in range(1, 5)]
    return names


def standard_param_names() -> list[tuple[str, str]]:
    """(name, ctype) of the parameters a client expects (docs/facts.md), all writable."""
    names: list[tuple[str, str]] = []
    for group in ("pid_attitude", "pid_rate"):
        for axis in ("roll", "pitch", "yaw"):
            names += [(f"{group}.{axis}_{term}", "float") for term in ("kp", "ki", "kd")]
    modes = ("stabModeRoll", "stabModePitch", "stabModeYaw")
    names += [(f"flightmode.{m}", "uint8_t") for m in modes]
    names += [("stabilizer.estimator", "uint8_t"), ("stabilizer.controller", "uint8_t")]
    return names


@dataclass(frozen=True, slots=True)
class RecordedSetpoint:
    roll_deg: float
    pitch_deg: float
    yawrate_deg_s: float
    thrust: int


@dataclass
class FakeFirmware:
    """A :class:`FirmwareBridge` for tests: values in dicts, setpoints recorded in order
(the newest ``max_records``).

    ``log_values`` and ``param_values`` map full names to values; ``log_types`` and
    ``param_types`` give their C types (default float); names in ``read_only`` have no
    setter. ``param_ranges`` maps names to the (lo, hi) a write must respect.
    ``setter_calls`` records every (name, value) the peer wrote.
    """

    log_values: dict[str, float] = field(default_factory=dict)
    log_types: dict[str, str] = field(default_factory=dict)
    param_values: dict[str, float] = field(default_factory=dict)
    param_types: dict[str, str] = field(default_factory=dict)
    read_only: frozenset[str] = frozenset()
    param_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    clock: Callable[[], float] = time.monotonic
    max_records: int = 10_000  # the newest setpoints and setter calls kept
    persistent: frozenset[str] = frozenset()  # params marked PARAM_PERSISTENT
    cf2: FakeCf2 | None = None  # the current firmware's surface; None: the thesis-era one

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._t0 = self.clock()
        self.setpoints: deque[RecordedSetpoint] = deque(maxlen=self.max_records)
        self.generic_setpoints: deque[tuple[int, bytes]] = deque(maxlen=self.max_records)
        self.setter_calls: deque[tuple[str, float]] = deque(maxlen=self.max_records)

    @classmethod
    def with_standard_names(cls, read_only: frozenset[str] = frozenset()) -> FakeFirmware:
        """Every standard log variable and parameter, values 0 except a 3.7 V battery."""
        logs = standard_log_names()
        params = standard_param_names()
        fake = cls(
            log_values={n: 0.0 for n, _ in logs},
            log_types=dict(logs),
            param_values={n: 0.0 for n, _ in params},
            param_types=dict(params),
            read_only=read_only,
        )
        fake.log_values["pm.vbat"] = 3.7
        return fake

    def log_variables(self) -> Sequence[LogVariable]:
        return [
            LogVariable(n, self.log_types.get(n, "float"), self._log_getter(n))
            for n in self.log_values
        ]

    def parameters(self) -> Sequence[Parameter]:
        return [
            Parameter(
                n,
                self.param_types.get(n, "float"),
                self._param_getter(n),
                None if n in self.read_only else self._param_setter(n),
                *self.param_ranges.get(n, (-math.inf, math.inf)),
                persistent=n in self.persistent,
            )
            for n in self.param_values
        ]

    def _log_getter(self, name: str) -> Callable[[], float]:
        return lambda: self.log_values[name]

    def _param_getter(self, name: str) -> Callable[[], float]:
        return lambda: self.param_values[name]

    def _param_setter(self, name: str) -> Callable[[float], None]:
        def set_value(value: float) -> None:
            with self._lock:
                self.param_values[name] = value
                self.setter_calls.append((name, value))

        return set_value

    def on_setpoint(
        self, roll_deg: float, pitch_deg: float, yawrate_deg_s: float, thrust: int
    ) -> None:
        with self._lock:
            self.setpoints.append(RecordedSetpoint(roll_deg, pitch_deg, yawrate_deg_s, thrust))

    def on_generic_setpoint(self, kind: int, payload: bytes) -> None:
        with self._lock:
            self.generic_setpoints.append((kind, bytes(payload)))

    def time_ms(self) -> int:
        return int((self.clock() - self._t0) * 1000.0)


TRAJECTORY_MEMORY_SIZE = 4096  # crtp_commander_high_level.c


@dataclass
class FakeCf2:
    """A :class:`Cf2Surface` for tests: records every call in ``calls`` as ``(name, args)``,
    in order; the ``hl_*`` calls return ``hl_result``. The trajectory memory is a real
    4096-byte buffer, the console a string that :meth:`print` appends to."""

    hl_result: int = 0
    info_bits: int = 0x0B  # can be armed, armed, can fly
    arm_accepted: bool = True
    max_records: int = 10_000
    release: str = "2026.08 (fake)"  # what firmware_version() answers
    device: str = "Crazyflie 2.1"  # what device_type_name() answers

    def __post_init__(self) -> None:
        self.calls: deque[tuple[str, tuple]] = deque(maxlen=self.max_records)
        self.memory = bytearray(TRAJECTORY_MEMORY_SIZE)
        self.console = ""

    def named(self, name: str) -> list[tuple]:
        """The arguments of every recorded call of ``name``, in order."""
        return [args for n, args in self.calls if n == name]

    def print(self, text: str) -> None:
        self.console += text

    def firmware_version(self) -> str:
        return self.release

    def device_type_name(self) -> str:
        return self.device

    def _record(self, name: str, *args: object) -> None:
        self.calls.append((name, args))

    def set_setpoint(self, setpoint: Setpoint) -> None:
        self._record("set_setpoint", setpoint)

    def notify_setpoints_stop(self, remain_valid_ms: int) -> None:
        self._record("notify_setpoints_stop", remain_valid_ms)

    def hl_takeoff(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int:
        self._record("hl_takeoff", height_m, duration_s, yaw_deg)
        return self.hl_result

    def hl_land(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int:
        self._record("hl_land", height_m, duration_s, yaw_deg)
        return self.hl_result

    def hl_takeoff_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                                 velocity_m_s: float) -> int:
        self._record("hl_takeoff_with_velocity", height_m, relative, yaw_deg, velocity_m_s)
        return self.hl_result

    def hl_land_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                              velocity_m_s: float) -> int:
        self._record("hl_land_with_velocity", height_m, relative, yaw_deg, velocity_m_s)
        return self.hl_result

    def hl_go_to(self, x: float, y: float, z: float, yaw_deg: float, duration_s: float,
                 relative: bool, linear: bool) -> int:
        self._record("hl_go_to", x, y, z, yaw_deg, duration_s, relative, linear)
        return self.hl_result

    def hl_stop(self) -> int:
        self._record("hl_stop")
        return self.hl_result

    def hl_spiral(self, angle_rad: float, radius0_m: float, radius_f_m: float, ascent_m: float,
                  duration_s: float, sideways: bool, clockwise: bool) -> int:
        self._record("hl_spiral", angle_rad, radius0_m, radius_f_m, ascent_m, duration_s,
                     sideways, clockwise)
        return self.hl_result

    def hl_define_trajectory(self, trajectory_id: int, kind: int, offset: int,
                             n_pieces: int) -> int:
        self._record("hl_define_trajectory", trajectory_id, kind, offset, n_pieces)
        return self.hl_result

    def hl_start_trajectory(self, trajectory_id: int, time_scale: float, relative: bool,
                            relative_yaw: bool, reversed_: bool) -> int:
        self._record("hl_start_trajectory", trajectory_id, time_scale, relative, relative_yaw,
                     reversed_)
        return self.hl_result

    def trajectory_size(self) -> int:
        return len(self.memory)

    def trajectory_read(self, offset: int, length: int) -> bytes | None:
        if offset < 0 or offset + length > len(self.memory):
            return None
        return bytes(self.memory[offset : offset + length])

    def trajectory_write(self, offset: int, data: bytes) -> bool:
        if offset < 0 or offset + len(data) > len(self.memory):
            return False
        self.memory[offset : offset + len(data)] = data
        self._record("trajectory_write", offset, bytes(data))
        return True

    def extpos(self, x: float, y: float, z: float) -> None:
        self._record("extpos", x, y, z)

    def extpose(self, x: float, y: float, z: float, qx: float, qy: float, qz: float,
                qw: float) -> None:
        self._record("extpose", x, y, z, qx, qy, qz, qw)

    def emergency_stop(self) -> None:
        self._record("emergency_stop")

    def emergency_stop_watchdog(self) -> None:
        self._record("emergency_stop_watchdog")

    def arm(self, armed: bool) -> bool:
        self._record("arm", armed)
        if self.arm_accepted:
            self.info_bits = self.info_bits | 0x02 if armed else self.info_bits & ~0x02
        return self.arm_accepted

    def recover(self) -> bool:
        self._record("recover")
        self.info_bits &= ~0x80
        return True

    def supervisor_info(self) -> int:
        return self.info_bits

    def take_console(self) -> str:
        text, self.console = self.console, ""
        return text
