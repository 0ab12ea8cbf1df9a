"""The ports of the current firmware, on :class:`~nanoflie.crtp.service.CrtpService`.

Memory (4), localization (6), the generic commander (7), the high-level commander (8) and
the supervisor (9). They reach the firmware through the bridge's ``cf2`` surface
(:class:`~nanoflie.crtp.bridge.Cf2Surface`). A bridge without one (the thesis-era
firmware) lists no memories, hands generic setpoints to ``on_generic_setpoint`` raw,
answers the supervisor from the configured bits, and only counts ports 6 and 8.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Protocol

import numpy as np

from nanoflie.crtp import generic as gen
from nanoflie.crtp.high_level import EBUSY, HighLevelPort
from nanoflie.crtp.localization import LocalizationPort
from nanoflie.crtp.memory import MemoryPort, trajectory_memory
from nanoflie.crtp.packets import Address, Packet, Port, ServiceConfig
from nanoflie.firmware.cf2.guard import setpoint_fields

if TYPE_CHECKING:
    from nanoflie.crtp.bridge import Cf2Surface, FirmwareBridge
    from nanoflie.crtp.params import ParamPort


class ServiceView(Protocol):
    """What the current firmware's ports use of the service that dispatches to them
    (:class:`~nanoflie.crtp.service.CrtpService` is one)."""

    bridge: FirmwareBridge
    config: ServiceConfig
    param: ParamPort
    cf2: Cf2Surface | None
    setpoints: int

    def error(self, kind: str, detail: str) -> None: ...

    def unserved(self, pk: Packet, what: str = "") -> list: ...

    def refuse(self, addr: Address, kind: str) -> None: ...

    def refuse_nonfinite(self, what: str, named, addr: Address) -> bool: ...

Out = list[tuple[int, int, bytes]]  # (port, channel, payload)

SUP_INFO, SUP_COMMAND = 0, 1
SUP_ARM, SUP_RECOVER, SUP_EMERGENCY_STOP, SUP_EMERGENCY_WATCHDOG = 1, 2, 3, 4
SUP_GET_STATE_BITFIELD, SUP_RESPONSE = 0x0C, 0x80
BIT_ARMED, BIT_CRASHED = 1, 7
GROUP_MASK_PARAM = "hlCommander.groupmask"


def is_command(pk: Packet) -> bool:
    """Would this packet change the vehicle (and so need the session's owner)?"""
    p, ch = pk.payload, pk.channel
    if pk.port in (Port.COMMANDER, Port.COMMANDER_GENERIC, Port.SETPOINT_HL):
        return True
    if pk.port == Port.LOCALIZATION:
        return not LocalizationPort.is_emergency(ch, p)
    if pk.port == Port.PARAM:
        return ch == 2 or (ch == 3 and p[:1] in (b"\x00", b"\x03", b"\x05"))
    if pk.port == Port.MEM:
        return ch == 2
    if pk.port == Port.SUPERVISOR:
        return ch == SUP_COMMAND and p[:1] in (bytes((SUP_ARM,)), bytes((SUP_RECOVER,)))
    return False


def is_stop(pk: Packet) -> bool:
    """A stop (zero-thrust RPYT, stop setpoint, high-level stop): the sender gives the
    vehicle up (session.py)."""
    p, ch = pk.payload, pk.channel
    if pk.port == Port.COMMANDER:
        return ch == 0 and len(p) >= 14 and p[12:14] == b"\x00\x00"
    if pk.port == Port.COMMANDER_GENERIC:
        return ch == 0 and p[:1] == b"\x00"
    if pk.port == Port.SETPOINT_HL:
        return p[:1] == b"\x03"
    return False


class ModernPorts:
    def __init__(self, svc: ServiceView):
        self.svc = svc
        cf2 = svc.cf2
        self._group_mask = 0
        self._mask_index = svc.param.toc.index_of(GROUP_MASK_PARAM)
        memories = []
        if cf2 is not None:
            memories.append(trajectory_memory(cf2.trajectory_size, cf2.trajectory_read,
                                              cf2.trajectory_write))
        self.memory = MemoryPort(memories)
        self.hl = None if cf2 is None else HighLevelPort(cf2, self.group_mask,
                                                         self.set_group_mask)
        self.loc = None if cf2 is None else LocalizationPort(cf2, svc.config.radio_id)

    # -- helpers ------------------------------------------------------------------------
    def group_mask(self) -> int:
        if self._mask_index is None:
            return self._group_mask
        return int(self.svc.param.params[self._mask_index].get())

    def set_group_mask(self, mask: int) -> None:
        param = None if self._mask_index is None else self.svc.param.params[self._mask_index]
        if param is not None and param.set is not None:
            param.set(float(mask))
        else:
            self._group_mask = mask

    def _call(self, kind: str, fn, *args):
        """Call the firmware; its exceptions are counted, never raised."""
        try:
            return fn(*args)
        except Exception as exc:
            self.svc.error(f"bridge_{kind}", repr(exc))
            return None

    def _info_bits(self) -> int:
        cf2 = self.svc.cf2
        if cf2 is None:
            return self.svc.config.supervisor_bits & 0xFFFF
        bits = self._call("supervisor", cf2.supervisor_info)
        return 0 if bits is None else int(bits) & 0xFFFF

    # -- memory (4) ---------------------------------------------------------------------
    def mem(self, pk: Packet) -> Out:
        try:
            result = self.memory.handle(pk.channel, pk.payload)
        except Exception as exc:  # the memory's callbacks are the bridge's
            self.svc.error("bridge_mem", repr(exc))
            return []
        if result.problem is not None:
            self.svc.error(result.kind, result.problem)
        return [] if result.reply is None else [(Port.MEM, *result.reply)]

    # -- generic commander (7) ----------------------------------------------------------
    def generic(self, pk: Packet, addr: Address) -> Out:
        svc, cf2 = self.svc, self.svc.cf2
        if pk.channel not in (0, 1):
            return svc.unserved(pk, "channels 0 (setpoints) and 1 (meta commands) are")
        if cf2 is None:
            if pk.channel != 0:
                return svc.unserved(pk, "the thesis-era firmware has no meta commands")
            if not pk.payload:
                svc.error("truncated", "generic setpoint without a type")
                return []
            svc.setpoints += 1
            self._call("setpoint", svc.bridge.on_generic_setpoint, pk.payload[0], pk.payload[1:])
            return []
        try:
            if pk.channel == 1:
                remain = gen.decode_notify_stop(pk.payload)
                self._call("setpoint", cf2.notify_setpoints_stop, remain)
                return []
            decoded = gen.decode_setpoint(pk.payload)
        except gen.DecodeError as exc:
            svc.error("bad_setpoint", str(exc))
            return []
        name = gen.TYPE_NAMES.get(pk.payload[0], f"type {pk.payload[0]}")
        if svc.refuse_nonfinite(f"{name} setpoint", setpoint_fields(decoded.setpoint), addr):
            return []
        svc.setpoints += 1
        if not decoded.known:  # the firmware sends the cleared setpoint on: motors stop
            svc.error("unknown_setpoint_type", f"generic setpoint type {pk.payload[0]}: sent as "
                      "a cleared (stop) setpoint, as the firmware does")
        self._call("setpoint", cf2.set_setpoint, decoded.setpoint)
        return []

    # -- high-level commander (8) -------------------------------------------------------
    def high_level(self, pk: Packet, addr: Address) -> Out:
        if self.hl is None:
            return self.svc.unserved(pk, "the thesis-era firmware has no high-level commander")
        try:
            with np.errstate(all="ignore"):  # a plan from 1e38 overflows silently, as in C
                result = self.hl.handle(pk.payload)
        except Exception as exc:
            self.svc.error("bridge_high_level", repr(exc))
            return [(Port.SETPOINT_HL, pk.channel, (pk.payload + bytes(3))[:3] + bytes((EBUSY,)))]
        if result.nonfinite is not None:
            self.svc.refuse_nonfinite(result.nonfinite[0], [result.nonfinite[1:]], addr)
        elif result.problem is not None:
            self.svc.error("high_level", result.problem)
        return [(Port.SETPOINT_HL, pk.channel, result.reply)] if result.reply else []

    # -- localization (6) ---------------------------------------------------------------
    def localization(self, pk: Packet, addr: Address) -> Out:
        if self.loc is None:
            return self.svc.unserved(pk, "the thesis-era firmware has no localization service")
        try:
            result = self.loc.handle(pk.channel, pk.payload)
        except Exception as exc:
            self.svc.error("bridge_localization", repr(exc))
            return []
        if result.nonfinite is not None:
            self.svc.refuse_nonfinite(result.nonfinite[0], [result.nonfinite[1:]], addr)
        elif result.problem is not None:
            self.svc.error("localization", result.problem)
        return [(Port.LOCALIZATION, ch, payload) for ch, payload in result.replies]

    # -- supervisor (9) -----------------------------------------------------------------
    def supervisor(self, pk: Packet) -> Out:
        p, cf2 = pk.payload, self.svc.cf2
        if pk.channel not in (SUP_INFO, SUP_COMMAND):
            return self.svc.unserved(pk, "channels 0 (info) and 1 (commands) are")
        if not p:
            self.svc.error("truncated", f"supervisor channel {pk.channel} packet without a command")
            return []
        cmd = p[0]
        if pk.channel == SUP_INFO:
            bits = self._info_bits()
            if cmd == SUP_GET_STATE_BITFIELD:
                payload = bytes((SUP_RESPONSE | cmd,)) + struct.pack("<H", bits)
                return [(Port.SUPERVISOR, 0, payload)]
            if 1 <= cmd <= 0x0B:
                return [(Port.SUPERVISOR, 0, bytes((SUP_RESPONSE | cmd, (bits >> (cmd - 1)) & 1)))]
            self.svc.error("unknown_command", f"supervisor info command {cmd}")
            return []
        if cmd in (SUP_EMERGENCY_STOP, SUP_EMERGENCY_WATCHDOG):
            if cf2 is None:
                return self.svc.unserved(pk, "the thesis-era firmware has no emergency stop")
            fn = cf2.emergency_stop if cmd == SUP_EMERGENCY_STOP else cf2.emergency_stop_watchdog
            self._call("supervisor", fn)
            return []
        if cmd == SUP_ARM:
            do_arm = bool(p[1]) if len(p) > 1 else False
            ok = True if cf2 is None else bool(self._call("supervisor", cf2.arm, do_arm))
            armed = (self._info_bits() >> BIT_ARMED) & 1 if cf2 is not None else int(do_arm)
            return [(Port.SUPERVISOR, 1, bytes((SUP_RESPONSE | cmd, int(ok), armed)))]
        if cmd == SUP_RECOVER:
            ok = True if cf2 is None else bool(self._call("supervisor", cf2.recover))
            recovered = 1 - ((self._info_bits() >> BIT_CRASHED) & 1)
            return [(Port.SUPERVISOR, 1, bytes((SUP_RESPONSE | cmd, int(ok), recovered)))]
        self.svc.error("unknown_command", f"supervisor command {cmd}")
        return []

    # -- refused: a command from an address that does not own the session -----------------
    def refused(self, pk: Packet, addr: Address) -> Out:
        svc, p, ch = self.svc, pk.payload, pk.channel
        kind = {Port.COMMANDER: "setpoint", Port.COMMANDER_GENERIC: "setpoint",
                Port.SETPOINT_HL: "high_level", Port.LOCALIZATION: "localization",
                Port.PARAM: "param_write", Port.MEM: "mem_write", Port.LOG: "log_control",
                Port.SUPERVISOR: "arming"}.get(pk.port, "command")
        svc.refuse(addr, kind)
        if pk.port == Port.PARAM:
            out = svc.param.write(p, allowed=False) if ch == 2 else svc.param.misc(p, False)
            return [(Port.PARAM, c, payload) for c, payload in out]
        if pk.port == Port.MEM:
            return [(Port.MEM, *self.memory.refuse_write(p))]
        if pk.port == Port.SETPOINT_HL and p and self.hl is not None:
            return [(Port.SETPOINT_HL, ch, (p + bytes(3))[:3] + bytes((EBUSY,)))]
        if pk.port == Port.SUPERVISOR:
            bits = self._info_bits()
            state = (bits >> BIT_ARMED) & 1 if p[0] == SUP_ARM else 1 - ((bits >> BIT_CRASHED) & 1)
            return [(Port.SUPERVISOR, 1, bytes((SUP_RESPONSE | p[0], 0, state)))]
        return []
