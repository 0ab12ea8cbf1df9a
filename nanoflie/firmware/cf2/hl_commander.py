"""The current firmware's high-level commander (``crtp_commander_high_level.c``).

A state machine over the planner (:mod:`~nanoflie.firmware.cf2.planner`): takeoff,
land, go to, stop, and trajectories defined on the 4096-byte trajectory memory (31 slots,
``poly4d`` pieces of 132 bytes). While the supervisor does not let the vehicle fly the
commander is blocked: a running plan is stopped and every motion command answers ``EBUSY``.
At 100 Hz it turns the planner's goal into a full-state setpoint (position, velocity,
acceleration, yaw), or the null setpoint while the planner is idle (motors off), or nothing
while it is disabled. The last setpoint it produced (or the state the commander last saw,
on a relax) is where the next plan starts.
"""

from __future__ import annotations

import math

from nanoflie.firmware.cf2.guard import setpoint_nonfinite
from nanoflie.firmware.cf2.types import Setpoint, StabMode, State, TrajPoint, Vec3

TRAJECTORY_MEMORY_SIZE = 4096
NUM_TRAJECTORY_DEFINITIONS = 31
TRAJECTORY_LOCATION_INVALID, TRAJECTORY_LOCATION_MEM = 0, 1
TRAJECTORY_TYPE_POLY4D, TRAJECTORY_TYPE_POLY4D_COMPRESSED = 0, 1
RATE_HL_COMMANDER_HZ = 100
ENOEXEC = 8  # newlib's errno values, as the firmware returns them
EBUSY = 16
ALL_GROUPS = 0
# planner.h
STATE_IDLE, STATE_FLYING, STATE_LANDING, STATE_DISABLED = 0, 1, 3, 4


def _vec(v: Vec3) -> Vec3:
    return Vec3(v.x, v.y, v.z)


class HighLevelCommander:
    """``crtp_commander_high_level.c``. Times ``t`` in seconds (``usecTimestamp() / 1e6``)."""

    def __init__(self) -> None:
        from nanoflie.firmware.cf2 import planner as _planner

        self._planner_module = _planner
        self.planner = _planner.Planner()
        self.memory = bytearray(TRAJECTORY_MEMORY_SIZE)
        # per slot: (location, type, offset, n_pieces)
        self.descriptions = [(TRAJECTORY_LOCATION_INVALID, 0, 0, 0)] * NUM_TRAJECTORY_DEFINITIONS
        self.group_mask = 0  # hlCommander.groupmask
        self.takeoff_velocity = 0.5  # hlCommander.vtoff
        self.landing_velocity = 0.5  # hlCommander.vland
        self.is_blocked = False
        self.pos, self.vel, self.yaw = Vec3(), Vec3(), 0.0  # last setpoint (yaw in rad)
        self._trajectory = None
        self.invalid_evaluations = 0  # plans disabled for a non-finite goal beyond x
        self.last_invalid = ""  # the setpoint field that was not finite

    # -- the stabilizer's side ---------------------------------------------------------------
    def get_setpoint(self, t: float, state: State, step: int) -> Setpoint | None:
        """``crtpCommanderHighLevelGetSetpoint``: a setpoint on 100 Hz steps, or None."""
        if step % (1000 // RATE_HL_COMMANDER_HZ) != 0:
            return None
        p = self.planner
        ev = p.current_goal(t)
        if p.is_disabled() or p.is_stopped():
            self.tell_state(state)
            return Setpoint() if p.is_stopped() else None
        if ev.pos.x != ev.pos.x:  # is_traj_eval_valid: NaN marks an invalid evaluation
            p.disable()
            return None
        sp = Setpoint()
        sp.position, sp.velocity, sp.acceleration = _vec(ev.pos), _vec(ev.vel), _vec(ev.acc)
        sp.jerk = _vec(ev.jerk)
        sp.attitude.yaw = math.degrees(ev.yaw)
        sp.attitude_rate.roll = math.degrees(ev.omega.x)
        sp.attitude_rate.pitch = math.degrees(ev.omega.y)
        sp.attitude_rate.yaw = math.degrees(ev.omega.z)
        m = sp.mode
        m.x = m.y = m.z = StabMode.ABS
        m.roll = m.pitch = m.quat = StabMode.DISABLE
        m.yaw = StabMode.ABS
        bad = setpoint_nonfinite(sp)
        if bad is not None:  # the C checks x only; any other NaN or inf is as invalid
            self.invalid_evaluations += 1
            self.last_invalid = bad
            p.disable()
            return None
        self.pos, self.vel, self.yaw = _vec(ev.pos), _vec(ev.vel), ev.yaw
        return sp

    def tell_state(self, state: State) -> None:
        """``crtpCommanderHighLevelTellState``."""
        self.pos, self.vel = _vec(state.position), _vec(state.velocity)
        self.yaw = math.radians(state.attitude.yaw)

    def block(self, do_block: bool) -> None:
        """``crtpCommanderBlock``: stop a running plan when the supervisor says no."""
        if do_block and not self.is_blocked:
            p = self.planner
            if not p.is_disabled() and not p.is_stopped():
                p.stop()
        self.is_blocked = do_block

    def stop_planner(self) -> None:
        """``crtpCommanderHighLevelStop`` (a higher-priority setpoint arrived)."""
        self.planner.stop()

    @property
    def info_bits(self) -> int:
        """The supervisor.info bits 0x100 (active), 0x200 (finished), 0x400 (disabled)."""
        return self._info_bits

    def update_info(self, t: float) -> None:
        s = int(self.planner.state)
        bits = 0x100 if (s & STATE_FLYING) == STATE_FLYING else 0
        if self.planner.is_finished(t):
            bits |= 0x200
        if s == STATE_DISABLED:
            bits |= 0x400
        self._info_bits = bits

    _info_bits = 0

    # -- commands ------------------------------------------------------------------------------
    def _in_group(self, g: int) -> bool:
        return g == ALL_GROUPS or (g & self.group_mask) != 0

    def _vertical(self, plan, t: float, height: float, yaw_rad: float | None, duration: float,
                  group_mask: int) -> int:
        """Takeoff or land (``plan`` is the planner's) to ``height``, with the firmware's
        checks; ``yaw_rad`` None keeps the current yaw."""
        if self.is_blocked:
            return EBUSY
        if not self._in_group(group_mask):
            return 0
        hover_yaw = self.yaw if yaw_rad is None else yaw_rad
        return plan(_vec(self.pos), self.yaw, height, hover_yaw, duration, t)

    def takeoff(self, t: float, height: float, yaw_rad: float | None, duration: float,
                group_mask: int = ALL_GROUPS) -> int:
        """COMMAND_TAKEOFF_2; ``yaw_rad`` None uses the current yaw."""
        return self._vertical(self.planner.takeoff, t, height, yaw_rad, duration, group_mask)

    def land(self, t: float, height: float, yaw_rad: float | None, duration: float,
             group_mask: int = ALL_GROUPS) -> int:
        """COMMAND_LAND_2."""
        return self._vertical(self.planner.land, t, height, yaw_rad, duration, group_mask)

    def takeoff_with_velocity(self, t: float, height: float, relative: bool,
                              yaw_rad: float | None, velocity: float,
                              group_mask: int = ALL_GROUPS) -> int:
        """COMMAND_TAKEOFF_WITH_VELOCITY (``velocity`` <= 0: ``hlCommander.vtoff``)."""
        h = height + self.pos.z if relative else height
        v = velocity if velocity > 0 else self.takeoff_velocity
        return self._vertical(self.planner.takeoff, t, h, yaw_rad, abs(h - self.pos.z) / v,
                              group_mask)

    def land_with_velocity(self, t: float, height: float, relative: bool,
                           yaw_rad: float | None, velocity: float,
                           group_mask: int = ALL_GROUPS) -> int:
        """COMMAND_LAND_WITH_VELOCITY (``velocity`` <= 0: ``hlCommander.vland``)."""
        h = self.pos.z - height if relative else height
        v = velocity if velocity > 0 else self.landing_velocity
        return self._vertical(self.planner.land, t, h, yaw_rad, abs(h - self.pos.z) / v,
                              group_mask)

    def stop(self, group_mask: int = ALL_GROUPS) -> int:
        """COMMAND_STOP (allowed even when blocked)."""
        if self._in_group(group_mask):
            self.planner.stop()
        return 0

    def go_to(
        self,
        t: float,
        pos: Vec3,
        yaw_rad: float,
        duration: float,
        relative: bool,
        linear: bool = False,
        group_mask: int = ALL_GROUPS,
    ) -> int:
        """COMMAND_GO_TO_2: from the last setpoint, or from the current goal while flying."""
        if self.is_blocked:
            return EBUSY
        if not self._in_group(group_mask):
            return 0
        p = self.planner
        if p.is_disabled() or p.is_stopped():
            ev = TrajPoint(pos=_vec(self.pos), vel=_vec(self.vel), yaw=self.yaw)
            return p.go_to_from(ev, relative, linear, pos, yaw_rad, duration, t)
        return p.go_to(relative, linear, pos, yaw_rad, duration, t)

    def spiral(
        self,
        t: float,
        angle: float,
        radius0: float,
        radius_f: float,
        ascent: float,
        duration: float,
        sideways: bool = False,
        clockwise: bool = False,
        group_mask: int = ALL_GROUPS,
    ) -> int:
        """COMMAND_SPIRAL: always from the last setpoint (position, velocity, yaw; no
        acceleration or yaw rate), never from the current goal, as ``spiral()`` does."""
        if self.is_blocked:
            return EBUSY
        if not self._in_group(group_mask):
            return 0
        ev = TrajPoint(pos=_vec(self.pos), vel=_vec(self.vel), yaw=self.yaw)
        return self.planner.spiral_from(
            ev, sideways, clockwise, angle, radius0, radius_f, ascent, duration, t
        )

    def define_trajectory(self, trajectory_id: int, kind: int, offset: int, n_pieces: int) -> int:
        """COMMAND_DEFINE_TRAJECTORY."""
        if not 0 <= trajectory_id < NUM_TRAJECTORY_DEFINITIONS:
            return ENOEXEC
        self.descriptions[trajectory_id] = (TRAJECTORY_LOCATION_MEM, kind, offset, n_pieces)
        return 0

    def start_trajectory(
        self,
        t: float,
        trajectory_id: int,
        time_scale: float,
        relative_position: bool,
        relative_yaw: bool,
        reversed_: bool,
        group_mask: int = ALL_GROUPS,
    ) -> int:
        """COMMAND_START_TRAJECTORY_2 on a poly4d trajectory in memory."""
        if self.is_blocked:
            return EBUSY
        if not self._in_group(group_mask) or not 0 <= trajectory_id < NUM_TRAJECTORY_DEFINITIONS:
            return 0
        location, kind, offset, n_pieces = self.descriptions[trajectory_id]
        if location != TRAJECTORY_LOCATION_MEM:
            return 0
        if kind == TRAJECTORY_TYPE_POLY4D_COMPRESSED:
            if time_scale != 1 or reversed_:
                return ENOEXEC
            return ENOEXEC  # compressed trajectories: not in the simulator (see docs)
        if kind != TRAJECTORY_TYPE_POLY4D:
            return 0
        try:
            traj = self._planner_module.trajectory_from_memory(
                self.memory, offset, n_pieces, t, time_scale
            )
        except ValueError:  # pieces past the memory's end: the C would read past it
            return ENOEXEC
        self._trajectory = traj
        return self.planner.start_trajectory(
            traj, reversed_, relative_position, relative_yaw, _vec(self.pos), self.yaw
        )

    # -- the trajectory memory (MEM_TYPE_TRAJ) -------------------------------------------------
    def write_memory(self, offset: int, data: bytes) -> bool:
        if offset < 0 or offset + len(data) > TRAJECTORY_MEMORY_SIZE:
            return False
        self.memory[offset : offset + len(data)] = data
        return True

    def read_memory(self, offset: int, length: int) -> bytes | None:
        if offset < 0 or offset + length > TRAJECTORY_MEMORY_SIZE:
            return None
        return bytes(self.memory[offset : offset + length])
