"""The CRTP layer's view of the ``cf2`` vehicle's onboard stack.

:class:`LockedCf2` implements :class:`~nanoflie.crtp.bridge.Cf2Surface` over a
:class:`~nanoflie.firmware.cf2.stack.Cf2Stack`: every call takes the vehicle's lock and
adds the simulated time, as the stack expects. :func:`find_stack` finds the stack on a
vehicle (``None`` for the thesis-era ``cf1_2014`` firmware). :func:`to_log` and
:func:`to_param` turn the stack's :class:`FirmwareVariable` and this package's
:class:`~nanoflie.crtp.sensor_vars.Var` into the peer's variables, with the lock held
around every getter and setter.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from nanoflie.crtp.bridge import LogVariable, Parameter
from nanoflie.crtp.sensor_vars import NOT_SIMULATED, Var
from nanoflie.firmware.cf2.stack import Cf2Stack
from nanoflie.firmware.cf2.types import FirmwareVariable, Setpoint

Lock = Any  # a threading.Lock or RLock (the vehicle's)


def find_stack(vehicle: Any) -> Cf2Stack | None:
    """The vehicle's :class:`Cf2Stack`, wherever the runtime keeps it, or None."""
    firmware = getattr(vehicle, "firmware", None)
    for owner, attr in ((firmware, "stack"), (vehicle, "stack"), (vehicle, "cf2"),
                        (vehicle, "firmware")):
        candidate = getattr(owner, attr, None) if owner is not None else None
        if isinstance(candidate, Cf2Stack):
            return candidate
    return None


class LockedCf2:
    """A :class:`Cf2Surface` over ``stack``: ``now()`` gives the simulated time."""

    def __init__(self, stack: Cf2Stack, lock: Lock, now: Callable[[], float]):
        self.stack = stack
        self.lock = lock
        self.now = now
        self.console_extra = ""  # the CRTP layer's own console lines, after the stack's
        self.last_emergency_stop_t: float | None = None

    def print(self, text: str) -> None:
        with self.lock:
            self.console_extra += text

    def firmware_version(self) -> str:
        return self.stack.firmware_version

    def device_type_name(self) -> str:
        return self.stack.device

    def receive_rpyt(self, roll: float, pitch_wire: float, yawrate: float, thrust: int) -> None:
        with self.lock:
            self.stack.receive_rpyt(self.now(), roll, pitch_wire, yawrate, thrust)

    def set_setpoint(self, setpoint: Setpoint) -> None:
        with self.lock:
            self.stack.set_setpoint(self.now(), setpoint)

    def notify_setpoints_stop(self, remain_valid_ms: int) -> None:
        with self.lock:
            self.stack.notify_setpoints_stop(self.now(), remain_valid_ms)

    def hl_takeoff(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int:
        with self.lock:
            return self.stack.hl_takeoff(self.now(), height_m, duration_s, yaw_deg)

    def hl_land(self, height_m: float, duration_s: float, yaw_deg: float | None) -> int:
        with self.lock:
            return self.stack.hl_land(self.now(), height_m, duration_s, yaw_deg)

    def hl_takeoff_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                                 velocity_m_s: float) -> int:
        with self.lock:
            return self.stack.hl_takeoff_with_velocity(
                self.now(), height_m, relative, yaw_deg, velocity_m_s
            )

    def hl_land_with_velocity(self, height_m: float, relative: bool, yaw_deg: float | None,
                              velocity_m_s: float) -> int:
        with self.lock:
            return self.stack.hl_land_with_velocity(
                self.now(), height_m, relative, yaw_deg, velocity_m_s
            )

    def hl_go_to(self, x: float, y: float, z: float, yaw_deg: float, duration_s: float,
                 relative: bool, linear: bool) -> int:
        with self.lock:
            return self.stack.hl_go_to(self.now(), x, y, z, yaw_deg, duration_s, relative, linear)

    def hl_stop(self) -> int:
        with self.lock:
            return self.stack.hl_stop(self.now())

    def hl_spiral(self, angle_rad: float, radius0_m: float, radius_f_m: float, ascent_m: float,
                  duration_s: float, sideways: bool, clockwise: bool) -> int:
        with self.lock:
            return self.stack.hl_spiral(self.now(), angle_rad, radius0_m, radius_f_m, ascent_m,
                                        duration_s, sideways, clockwise)

    def hl_define_trajectory(self, trajectory_id: int, kind: int, offset: int,
                             n_pieces: int) -> int:
        with self.lock:
            return self.stack.hl_define_trajectory(trajectory_id, kind, offset, n_pieces)

    def hl_start_trajectory(self, trajectory_id: int, time_scale: float, relative: bool,
                            relative_yaw: bool, reversed_: bool) -> int:
        with self.lock:
            return self.stack.hl_start_trajectory(self.now(), trajectory_id, time_scale,
                                                  relative, relative_yaw, reversed_)

    def trajectory_size(self) -> int:
        with self.lock:
            return len(self.stack.trajectory_memory)

    def trajectory_read(self, offset: int, length: int) -> bytes | None:
        with self.lock:
            mem = self.stack.trajectory_memory
            if offset < 0 or offset + length > len(mem):
                return None
            return bytes(mem[offset : offset + length])

    def trajectory_write(self, offset: int, data: bytes) -> bool:
        with self.lock:
            mem = self.stack.trajectory_memory
            if offset < 0 or offset + len(data) > len(mem):
                return False
            mem[offset : offset + len(data)] = data
            return True

    def extpos(self, x: float, y: float, z: float) -> None:
        with self.lock:
            self.stack.extpos(self.now(), x, y, z)

    def extpose(self, x: float, y: float, z: float, qx: float, qy: float, qz: float,
                qw: float) -> None:
        with self.lock:
            self.stack.extpose(self.now(), x, y, z, qx, qy, qz, qw)

    def emergency_stop(self) -> None:
        with self.lock:
            self.last_emergency_stop_t = self.now()
            self.stack.emergency_stop(self.now())

    def emergency_stop_watchdog(self) -> None:
        with self.lock:
            self.stack.emergency_stop_watchdog(self.now())

    def arm(self, armed: bool) -> bool:
        with self.lock:
            return bool(self.stack.arm(self.now(), armed))

    def recover(self) -> bool:
        with self.lock:
            return bool(self.stack.recover(self.now()))

    def supervisor_info(self) -> int:
        with self.lock:
            return int(self.stack.supervisor_info)

    def take_console(self) -> str:
        with self.lock:
            text, self.console_extra = self.stack.take_console() + self.console_extra, ""
            return text


def _locked(lock: Lock, fn: Callable[[], float]) -> Callable[[], float]:
    def get() -> float:
        with lock:
            return float(fn())

    return get


def _locked_set(lock: Lock, fn: Callable[[float], None]) -> Callable[[float], None]:
    def set_value(value: float) -> None:
        with lock:
            fn(value)

    return set_value


def to_log(v: FirmwareVariable | Var, lock: Lock) -> LogVariable:
    assert v.get is not None, f"log variable {v.name} needs a getter"
    return LogVariable(v.name, v.ctype, _locked(lock, v.get))


def firmware_param(v: FirmwareVariable, lock: Lock) -> Parameter:
    setter = None if v.set is None else _locked_set(lock, v.set)
    return Parameter(v.name, v.ctype, _locked(lock, v.get), setter, v.lo, v.hi, v.persistent)


def stored_param(v: Var, lock: Lock, on_write: Callable[[str, float], None]) -> Parameter:
    """A param that keeps its value in a cell (the platform groups of sensor_vars)."""
    cell = [float(v.default)]

    def set_value(value: float) -> None:
        with lock:
            cell[0] = float(value)
        on_write(v.name, value)

    getter = v.get if v.get is not None else (lambda: cell[0])
    return Parameter(v.name, v.ctype, _locked(lock, getter), set_value if v.writable else None,
                     v.lo, v.hi, v.persistent)


def console_for_untested(surface: LockedCf2 | None) -> Callable[[str, float], None]:
    """A write hook that tells the console when a param would start something not simulated."""

    def on_write(name: str, value: float) -> None:
        if surface is not None and name in NOT_SIMULATED and value:
            surface.print(f"nanoflie: {name} is not simulated; the value is kept\n")

    return on_write
