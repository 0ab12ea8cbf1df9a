"""The current firmware's commander (``commander.c``) and its legacy RPYT decoder
(``crtp_commander_rpyt.c``).

:class:`Commander` holds one setpoint and the priority of its source. A source writes only at
its priority or above; a write stamps the setpoint with the firmware tick (ms of uptime) and,
above the high-level priority, stops the high-level planner. ``notify setpoints stop`` relaxes
the priority to the lowest, so the high-level commander's setpoints take over again. The
watchdog that acts on the setpoint's age lives in the supervisor
(:mod:`~nanoflie.firmware.cf2.supervisor`), as in the firmware.

:class:`RpytDecoder` turns a legacy 3:0 packet into a setpoint: thrust under 1000 is 0,
capped at 60000; the thrust lock (engaged while the commander is at the disable priority)
holds thrust at 0 until a packet with thrust 0 arrives; roll and pitch are angles (or rates
with ``flightmode.stabModeRoll/Pitch`` = 0), the yaw is a rate, inverted (the legacy
convention), unless ``flightmode.stabModeYaw`` = 1. ``flightmode.althold``, ``poshold`` and
``posSet`` give the firmware's assist modes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from nanoflie.firmware.cf2.types import (
    Attitude,
    Quaternion,
    Setpoint,
    SetpointMode,
    StabMode,
    State,
    Vec3,
)

# commander.h
PRIORITY_DISABLE = 0
PRIORITY_LOWEST = 1
PRIORITY_HIGHLEVEL = 1
PRIORITY_CRTP = 2
PRIORITY_EXTRX = 3

# crtp_commander_rpyt.c
MIN_THRUST = 1000
MAX_THRUST = 60000
RATE, ANGLE = 0, 1  # RPYType
CAREFREE, PLUSMODE, XMODE = 0, 1, 2  # YawModeType


def uptime_ms(t: float) -> int:
    """The firmware's tick count (ms since boot) at simulated time ``t``."""
    return int(round(t * 1000.0))


def _v(v: Vec3) -> Vec3:
    return Vec3(v.x, v.y, v.z)


def copy_setpoint(s: Setpoint) -> Setpoint:
    """A deep copy of ``s`` (``setpoint_t`` is a value type in C)."""
    a, r, q, m = s.attitude, s.attitude_rate, s.attitude_quaternion, s.mode
    return Setpoint(
        s.timestamp,
        Attitude(a.roll, a.pitch, a.yaw),
        Attitude(r.roll, r.pitch, r.yaw),
        Quaternion(q.x, q.y, q.z, q.w),
        s.thrust,
        _v(s.position),
        _v(s.velocity),
        _v(s.acceleration),
        _v(s.jerk),
        s.velocity_body,
        SetpointMode(m.x, m.y, m.z, m.roll, m.pitch, m.yaw, m.quat),
    )


def copy_state(s: State) -> State:
    a, q = s.attitude, s.attitude_quaternion
    return State(
        Attitude(a.roll, a.pitch, a.yaw),
        Quaternion(q.x, q.y, q.z, q.w),
        _v(s.position),
        _v(s.velocity),
        _v(s.acc),
    )


class Commander:
    """``commander.c``: the setpoint of the highest-priority source, and its age.

    ``stop_high_level`` is called when a source above the high-level priority writes
    (``crtpCommanderHighLevelStop``); ``tell_state`` on a relax
    (``crtpCommanderHighLevelTellState``).
    """

    def __init__(
        self,
        stop_high_level: Callable[[], None] = lambda: None,
        tell_state: Callable[[State], None] = lambda s: None,
    ):
        self._setpoint = Setpoint()  # the null setpoint: every axis disabled, thrust 0
        self.priority = PRIORITY_DISABLE
        self.last_state = State()
        self.last_update_ms = 0
        self.enable_high_level = 0  # commander.enHighLevel: declared, unused by 2026.08
        self._stop_high_level = stop_high_level
        self._tell_state = tell_state

    def set_setpoint(self, t: float, setpoint: Setpoint, priority: int) -> bool:
        """``commanderSetSetpoint``; returns whether the setpoint was taken."""
        if priority < self.priority:
            return False
        sp = copy_setpoint(setpoint)
        sp.timestamp = uptime_ms(t)
        setpoint.timestamp = sp.timestamp
        self._setpoint = sp
        self.priority = priority
        if priority > PRIORITY_HIGHLEVEL:
            self._stop_high_level()
        return True

    def clear(self) -> None:
        """Back to the null setpoint at the disable priority (a faulted loop's reset)."""
        self._setpoint = Setpoint()
        self.priority = PRIORITY_DISABLE

    def relax_priority(self) -> None:
        """``commanderRelaxPriority`` (the notify-setpoints-stop meta command)."""
        self._tell_state(self.last_state)
        self.priority = PRIORITY_LOWEST

    def get_setpoint(self, state: State) -> Setpoint:
        """``commanderGetSetpoint``: a copy of the current setpoint; remembers ``state``."""
        sp = copy_setpoint(self._setpoint)
        self.last_update_ms = sp.timestamp
        self.last_state = state
        return sp

    def inactivity_ms(self, t: float) -> int:
        return uptime_ms(t) - self.last_update_ms

    @property
    def setpoint(self) -> Setpoint:
        """The stored setpoint (read-only view for logging)."""
        return self._setpoint


@dataclass
class FlightModeParams:
    """The ``flightmode`` param group of ``crtp_commander_rpyt.c``."""

    althold: int = 0
    poshold: int = 0
    posSet: int = 0
    yawMode: int = XMODE
    stabModeRoll: int = ANGLE
    stabModePitch: int = ANGLE
    stabModeYaw: int = RATE


class RpytDecoder:
    """``crtpCommanderRpytDecodeSetpoint`` on a persistent setpoint, as the firmware's static."""

    def __init__(self, reset_position_pids: Callable[[], None] = lambda: None):
        self.params = FlightModeParams()
        self.thrust_locked = True
        self._mode_set = False
        self._sp = Setpoint()
        self._reset_position_pids = reset_position_pids

    def decode(
        self, roll: float, pitch: float, yaw: float, thrust_raw: int, active_priority: int
    ) -> Setpoint:
        """The setpoint for one packet (``pitch`` as on the wire, already negated by cflib)."""
        sp, p = self._sp, self.params
        raw = int(thrust_raw) & 0xFFFF
        if active_priority == PRIORITY_DISABLE:
            self.thrust_locked = True
        if raw == 0:
            self.thrust_locked = False
        sp.thrust = 0.0 if (self.thrust_locked or raw < MIN_THRUST) else float(min(raw, MAX_THRUST))
        if p.althold:
            if not self._mode_set:
                self._mode_set = True
                self._reset_position_pids()
            sp.thrust = 0.0
            sp.mode.z = StabMode.VELOCITY
            sp.velocity.z = (float(raw) - 32767.0) / 32767.0
        else:
            sp.mode.z = StabMode.DISABLE
            self._mode_set = False
        self._roll_pitch(sp, roll, pitch, raw)
        if not p.posSet:
            if p.stabModeYaw == RATE:
                sp.attitude_rate.yaw = -yaw  # legacy rate input is inverted
                if p.yawMode == PLUSMODE:
                    _rotate_yaw(sp, 0.7853981633974483)
                sp.mode.yaw = StabMode.VELOCITY
            else:
                sp.mode.yaw = StabMode.ABS
                sp.attitude_rate.yaw = 0.0
                sp.attitude.yaw = yaw
        return sp

    def _roll_pitch(self, sp: Setpoint, roll: float, pitch: float, raw: int) -> None:
        p = self.params
        if p.poshold:
            sp.mode.x = sp.mode.y = StabMode.VELOCITY
            sp.mode.roll = sp.mode.pitch = StabMode.DISABLE
            sp.velocity.x = pitch / 30.0
            sp.velocity.y = roll / 30.0
            sp.attitude.roll = sp.attitude.pitch = 0.0
        elif p.posSet and raw != 0:
            sp.mode.x = sp.mode.y = sp.mode.z = StabMode.ABS
            sp.mode.roll = sp.mode.pitch = StabMode.DISABLE
            sp.mode.yaw = StabMode.ABS
            sp.position.x, sp.position.y, sp.position.z = -pitch, roll, raw / 1000.0
            sp.attitude.roll = sp.attitude.pitch = 0.0
            sp.thrust = 0.0
        else:
            sp.mode.x = sp.mode.y = StabMode.DISABLE
            if p.stabModeRoll == RATE:
                sp.mode.roll = StabMode.VELOCITY
                sp.attitude_rate.roll, sp.attitude.roll = roll, 0.0
            else:
                sp.mode.roll = StabMode.ABS
                sp.attitude_rate.roll, sp.attitude.roll = 0.0, roll
            if p.stabModePitch == RATE:
                sp.mode.pitch = StabMode.VELOCITY
                sp.attitude_rate.pitch, sp.attitude.pitch = pitch, 0.0
            else:
                sp.mode.pitch = StabMode.ABS
                sp.attitude_rate.pitch, sp.attitude.pitch = 0.0, pitch
            sp.velocity.x = sp.velocity.y = 0.0


def _rotate_yaw(sp: Setpoint, yaw_rad: float) -> None:
    import math

    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    r, p = sp.attitude.roll, sp.attitude.pitch
    sp.attitude.roll = r * c - p * s
    sp.attitude.pitch = p * c + r * s
