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

from nanoflie.sim.crtp.toc import ctype_named, split_name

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
