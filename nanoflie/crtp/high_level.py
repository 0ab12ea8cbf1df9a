"""The high-level commander's port (CRTP port 8), as ``crtp_commander_high_level.c`` runs it.

A packet is ``[command, data...]``; every command is answered on the same port and channel
with the first three bytes of the request and the command's result in the fourth (0 ok, or an
errno: ``ENOEXEC`` for an unknown command, ``EBUSY`` while the supervisor blocks the
commander), as the firmware's task does. Most commands start with a group mask: the command
applies when the mask is 0 (all groups) or shares a bit with ``hlCommander.groupmask``;
otherwise it is answered 0 and does nothing. Yaw travels in radians on the wire and reaches
:class:`~nanoflie.crtp.bridge.Cf2Surface` in degrees.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from nanoflie.crtp.bridge import Cf2Surface

ENOEXEC = 8
EBUSY = 16
EINVAL = 22  # a NaN or infinite argument: refused before it reaches the planner
ALL_GROUPS = 0

SET_GROUP_MASK, TAKEOFF, LAND, STOP, GO_TO, START_TRAJECTORY, DEFINE_TRAJECTORY = range(7)
TAKEOFF_2, LAND_2, TAKEOFF_WITH_VELOCITY, LAND_WITH_VELOCITY, SPIRAL, GO_TO_2 = range(7, 13)
START_TRAJECTORY_2 = 13
TRAJECTORY_LOCATION_MEM = 1
NUM_TRAJECTORY_DEFINITIONS = 31  # crtp_commander_high_level.h

# command: (struct of its data, name)
_LAYOUTS: dict[int, tuple[struct.Struct, str]] = {
    SET_GROUP_MASK: (struct.Struct("<B"), "set group mask"),
    TAKEOFF: (struct.Struct("<Bff"), "takeoff"),
    LAND: (struct.Struct("<Bff"), "land"),
    STOP: (struct.Struct("<B"), "stop"),
    GO_TO: (struct.Struct("<BBfffff"), "go to"),
    START_TRAJECTORY: (struct.Struct("<BBBBf"), "start trajectory"),
    DEFINE_TRAJECTORY: (struct.Struct("<BBBIB"), "define trajectory"),
    TAKEOFF_2: (struct.Struct("<Bff?f"), "takeoff"),
    LAND_2: (struct.Struct("<Bff?f"), "land"),
    TAKEOFF_WITH_VELOCITY: (struct.Struct("<Bf?f?f"), "takeoff with velocity"),
    LAND_WITH_VELOCITY: (struct.Struct("<Bf?f?f"), "land with velocity"),
    SPIRAL: (struct.Struct("<BBBfffff"), "spiral"),
    GO_TO_2: (struct.Struct("<BBBfffff"), "go to"),
    START_TRAJECTORY_2: (struct.Struct("<BBBBBf"), "start trajectory"),
}


@dataclass(frozen=True, slots=True)
class HlResult:
    """The reply payload, and why a command did nothing (``None``: it ran)."""

    reply: bytes
    problem: str | None = None
    nonfinite: tuple[str, str, float] | None = None  # (what, field, value) of a refused one


class HighLevelPort:
    """Decodes port-8 commands into :class:`Cf2Surface` calls.

    ``group_mask`` reads ``hlCommander.groupmask`` and ``set_group_mask`` writes it (the
    deprecated command 0 still sets it in the firmware).
    """

    def __init__(self, surface: Cf2Surface, group_mask: Callable[[], int],
                 set_group_mask: Callable[[int], None]):
        self.surface = surface
        self.group_mask = group_mask
        self.set_group_mask = set_group_mask

    def handle(self, payload: bytes) -> HlResult:
        if not payload:
            return HlResult(b"", "high-level packet without a command")
        command, data = payload[0], payload[1:]
        layout = _LAYOUTS.get(command)
        if layout is None:
            return HlResult(_reply(payload, ENOEXEC), f"unknown high-level command {command}")
        fmt, name = layout
        if len(data) < fmt.size:
            return HlResult(_reply(payload, ENOEXEC),
                            f"{name} command of {len(data)} data bytes, needs {fmt.size}")
        fields = fmt.unpack_from(data)
        for i, value in enumerate(fields):
            if isinstance(value, float) and not math.isfinite(value):
                return HlResult(_reply(payload, EINVAL), f"{name}: a non-finite value",
                                (f"high-level {name}", f"float field {i + 1}", value))
        if command == SET_GROUP_MASK:
            self.set_group_mask(fields[0])
            return HlResult(_reply(payload, 0))
        if command == DEFINE_TRAJECTORY:
            return HlResult(_reply(payload, self._define(*fields)))
        if not self._in_group(fields[0]):
            return HlResult(_reply(payload, 0), f"{name} for group mask {fields[0]:#04x}: not ours")
        return HlResult(_reply(payload, self._run(command, fields[1:])))

    def _in_group(self, mask: int) -> bool:
        return mask == ALL_GROUPS or (mask & (self.group_mask() & 0xFF)) != 0

    def _define(self, trajectory_id: int, location: int, kind: int, offset: int,
                n_pieces: int) -> int:
        if trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
            return ENOEXEC
        if location != TRAJECTORY_LOCATION_MEM:
            return 0  # the firmware stores it; starting it later does nothing
        return self.surface.hl_define_trajectory(trajectory_id, kind, offset, n_pieces)

    def _run(self, command: int, f: tuple) -> int:
        s = self.surface
        if command in (TAKEOFF, LAND):  # the deprecated ones hover at yaw 0
            fn = s.hl_takeoff if command == TAKEOFF else s.hl_land
            return fn(f[0], f[1], 0.0)
        if command in (TAKEOFF_2, LAND_2):
            height, yaw_rad, use_current_yaw, duration = f
            fn = s.hl_takeoff if command == TAKEOFF_2 else s.hl_land
            return fn(height, duration, None if use_current_yaw else math.degrees(yaw_rad))
        if command in (TAKEOFF_WITH_VELOCITY, LAND_WITH_VELOCITY):
            height, relative, yaw_rad, use_current_yaw, velocity = f
            fn = s.hl_takeoff_with_velocity if command == TAKEOFF_WITH_VELOCITY else (
                s.hl_land_with_velocity)
            yaw_deg = None if use_current_yaw else math.degrees(yaw_rad)
            return fn(height, bool(relative), yaw_deg, velocity)
        if command == STOP:
            return s.hl_stop()
        if command == SPIRAL:
            sideways, clockwise, angle_rad, r0, rf, ascent, duration = f
            return s.hl_spiral(angle_rad, r0, rf, ascent, duration, bool(sideways),
                               bool(clockwise))
        if command == GO_TO:
            relative, x, y, z, yaw_rad, duration = f
            return s.hl_go_to(x, y, z, math.degrees(yaw_rad), duration, bool(relative), False)
        if command == GO_TO_2:
            relative, linear, x, y, z, yaw_rad, duration = f
            return s.hl_go_to(x, y, z, math.degrees(yaw_rad), duration, bool(relative),
                              bool(linear))
        if command == START_TRAJECTORY:
            relative, reversed_, trajectory_id, time_scale = f
            return self._start(trajectory_id, time_scale, bool(relative), False, bool(reversed_))
        relative, relative_yaw, reversed_, trajectory_id, time_scale = f
        return self._start(trajectory_id, time_scale, bool(relative), bool(relative_yaw),
                           bool(reversed_))

    def _start(self, trajectory_id: int, time_scale: float, relative: bool,
               relative_yaw: bool, reversed_: bool) -> int:
        if trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
            return 0  # the firmware answers 0 and starts nothing
        return self.surface.hl_start_trajectory(trajectory_id, time_scale, relative,
                                                relative_yaw, reversed_)


def _reply(payload: bytes, result: int) -> bytes:
    """The firmware's answer: ``p.data[3] = ret; p.size = 4`` on the received packet."""
    head = (payload + bytes(3))[:3]
    return head + bytes((result & 0xFF,))
