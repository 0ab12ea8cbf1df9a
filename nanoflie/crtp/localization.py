"""The localization service (CRTP port 6), as ``crtp_localization_service.c`` handles it.

- Channel 0, external position: ``<fff`` x, y, z in metres.
- Channel 1, generic: ``[type, data...]``: 3 emergency stop and 4 emergency-stop watchdog
  (the deprecated path; cflib uses the supervisor port from protocol 12), 8 external pose
  ``<7f`` (x, y, z, qx, qy, qz, qw), 9 packed external poses (11-byte items: id, x, y, z in
  mm as int16, a compressed quaternion), 2 a short LPP packet (answered ``[2, dest, 0]``:
  there is no Loco deck), 11 persist Lighthouse data (answered ``[11, 0]``: no deck).
- Channel 2, packed external positions: 7-byte items (id, x, y, z in mm as int16).

Packed items whose id is not this Crazyflie's (the last byte of its radio address,
``0xE7`` by default) are other Crazyflies' positions, which the firmware hands to its peer
localization; the simulation has none and counts them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from nanoflie.crtp.bridge import Cf2Surface
from nanoflie.crtp.generic import f32, quat_decompress

EXT_POSITION, GENERIC, EXT_POSITION_PACKED = 0, 1, 2
LPS_SHORT_LPP_PACKET, EMERGENCY_STOP, EMERGENCY_STOP_WATCHDOG = 2, 3, 4
EXT_POSE, EXT_POSE_PACKED, LH_PERSIST_DATA = 8, 9, 11
DEFAULT_ID = 0xE7  # the default radio address 0xE7E7E7E7E7, last byte

_POS = struct.Struct("<fff")
_POSE = struct.Struct("<fffffff")
_POS_ITEM = struct.Struct("<Bhhh")
_POSE_ITEM = struct.Struct("<BhhhI")


@dataclass
class LocalizationResult:
    """Replies to send, and what the packet was (``kind``) or why it did nothing."""

    replies: list[tuple[int, bytes]] = field(default_factory=list)  # (channel, payload)
    kind: str = ""
    problem: str | None = None
    nonfinite: tuple[str, str, float] | None = None  # (what, field, value) of a refused one


def _nonfinite(what: str, names: str, values: tuple[float, ...]) -> LocalizationResult | None:
    """A refusal when one of ``values`` is NaN or infinite (the C would feed it to the
    Kalman filter, whose state it poisons for good)."""
    for name, value in zip(names.split(), values, strict=True):
        if not math.isfinite(value):
            return LocalizationResult(kind="nonfinite", problem=f"{what}: {name} = {value}",
                                      nonfinite=(what, name, value))
    return None


def _mm(v: int) -> float:
    return f32(f32(v) / f32(1000.0))


class LocalizationPort:
    def __init__(self, surface: Cf2Surface, my_id: int = DEFAULT_ID):
        self.surface = surface
        self.my_id = my_id
        self.others = 0  # packed items for other Crazyflies

    @staticmethod
    def is_emergency(channel: int, payload: bytes) -> bool:
        """An emergency stop (or its watchdog): served whoever sends it."""
        return channel == GENERIC and payload[:1] in (bytes((EMERGENCY_STOP,)),
                                                      bytes((EMERGENCY_STOP_WATCHDOG,)))

    def handle(self, channel: int, payload: bytes) -> LocalizationResult:
        if channel == EXT_POSITION:
            if len(payload) < _POS.size:
                return LocalizationResult(problem=f"extpos of {len(payload)} bytes, needs 12")
            pos = _POS.unpack_from(payload)
            refused = _nonfinite("external position", "x y z", pos)
            if refused is not None:
                return refused
            self.surface.extpos(*pos)
            return LocalizationResult(kind="extpos")
        if channel == EXT_POSITION_PACKED:
            return self._packed_positions(payload)
        if channel == GENERIC:
            if not payload:
                return LocalizationResult(problem="generic localization packet without a type")
            return self._generic(payload[0], payload)
        return LocalizationResult(problem=f"localization channel {channel} is not served")

    def _generic(self, kind: int, p: bytes) -> LocalizationResult:
        s = self.surface
        if kind == EMERGENCY_STOP:
            s.emergency_stop()
            return LocalizationResult(kind="emergency_stop")
        if kind == EMERGENCY_STOP_WATCHDOG:
            s.emergency_stop_watchdog()
            return LocalizationResult(kind="emergency_stop_watchdog")
        if kind == EXT_POSE:
            if len(p) < 1 + _POSE.size:
                return LocalizationResult(problem=f"extpose of {len(p)} bytes, needs 29")
            pose = _POSE.unpack_from(p, 1)
            refused = _nonfinite("external pose", "x y z qx qy qz qw", pose)
            if refused is not None:
                return refused
            s.extpose(*pose)
            return LocalizationResult(kind="extpose")
        if kind == EXT_POSE_PACKED:
            for i in range((len(p) - 1) // _POSE_ITEM.size):
                item_id, x, y, z, quat = _POSE_ITEM.unpack_from(p, 1 + i * _POSE_ITEM.size)
                if item_id != self.my_id:
                    self.others += 1
                    continue
                q = quat_decompress(quat)
                refused = _nonfinite("packed external pose", "qx qy qz qw", q)
                if refused is not None:  # three large components: 1 - their squares < 0
                    return refused
                s.extpose(_mm(x), _mm(y), _mm(z), *q)
            return LocalizationResult(kind="extpose_packed")
        if kind == LPS_SHORT_LPP_PACKET:
            if len(p) < 2:
                return LocalizationResult(problem="short LPP packet without a destination")
            return LocalizationResult([(GENERIC, bytes((LPS_SHORT_LPP_PACKET, p[1], 0)))],
                                      "lpp_short", "no Loco deck: LPP packet not sent")
        if kind == LH_PERSIST_DATA:
            if len(p) < 5:
                return LocalizationResult(problem="Lighthouse persist request of "
                                          f"{len(p)} bytes, needs 5")
            return LocalizationResult([(GENERIC, bytes((LH_PERSIST_DATA, 0)))],
                                      "lh_persist", "no Lighthouse deck: nothing persisted")
        return LocalizationResult(problem=f"localization type {kind} is not served")

    def _packed_positions(self, p: bytes) -> LocalizationResult:
        for i in range(len(p) // _POS_ITEM.size):
            item_id, x, y, z = _POS_ITEM.unpack_from(p, i * _POS_ITEM.size)
            if item_id != self.my_id:
                self.others += 1
                continue
            self.surface.extpos(_mm(x), _mm(y), _mm(z))
        return LocalizationResult(kind="extpos_packed")
