"""The CRTP services of a simulated Crazyflie, without sockets or threads.

:class:`CrtpService` takes one parsed packet and the sender's address and returns the
replies, each addressed to whoever sent the request. cflib has no retries and no timeouts
over UDP, so every request it waits on is answered, with an error code where the protocol
has one. Anything malformed is counted by kind in ``errors`` and reported through
``on_error``; nothing here raises on wire data.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from nanoflie.sim.crtp import logblocks as lb
from nanoflie.sim.crtp.bridge import FirmwareBridge, Parameter
from nanoflie.sim.crtp.packets import MAX_PAYLOAD, Packet, Port, build_packet, parse_rpyt, read_u16
from nanoflie.sim.crtp.toc import (
    CMD_TOC_INFO_V1,
    CMD_TOC_INFO_V2,
    CMD_TOC_ITEM_V1,
    CMD_TOC_ITEM_V2,
    Toc,
    build_toc,
    pack_value,
    unpack_value,
)

Address = tuple[str, int]
Reply = tuple[Address, bytes]

LINK_MAGIC = b"Bitcraze Crazyflie"
EACCES = 13
ERANGE = 34
SCAN_PROBE = b"\xff"

# Log control commands (log.c).
LOG_DELETE, LOG_START, LOG_STOP, LOG_RESET = 2, 3, 4, 5
LOG_CREATE_V1, LOG_APPEND_V1, LOG_CREATE_V2, LOG_APPEND_V2, LOG_START_V2 = 0, 1, 6, 7, 8
# Param misc commands (param_logic.c).
MISC_SETBYNAME, MISC_VALUE_UPDATED = 0, 1
MISC_EXTENDED_V1, MISC_DEFAULT_V1, MISC_EXTENDED_V2, MISC_DEFAULT_V2 = 2, 6, 7, 8
MISC_PERSISTENT = (3, 4, 5)
SUPERVISOR_GET_STATE, SUPERVISOR_ARM, SUPERVISOR_RECOVER = 0x0C, 0x01, 0x02


@dataclass(frozen=True)
class ServiceConfig:
    protocol_version: int = 12
    firmware_version: str = "nanoflie-sim"
    supervisor_bits: int = 0x0B  # can be armed, is armed, can fly


class CrtpService:
    """Protocol state of one simulated Crazyflie. Not thread-safe: one caller at a time."""

    def __init__(
        self,
        bridge: FirmwareBridge,
        config: ServiceConfig | None = None,
        on_error: Callable[[str, str], None] | None = None,
    ):
        self.bridge = bridge
        self.config = config or ServiceConfig()
        self.on_error = on_error
        log_vars = list(bridge.log_variables())
        self.params: list[Parameter] = list(bridge.parameters())
        self.log_toc: Toc = build_toc("log", [(v.name, v.ctype, False) for v in log_vars])
        self.param_toc: Toc = build_toc(
            "param", [(p.name, p.ctype, p.read_only) for p in self.params]
        )
        self._log_getters = [v.get for v in log_vars]
        self._defaults = [self._safe_get(p) for p in self.params]
        self.blocks = lb.LogBlocks(self.log_toc)
        self.client: Address | None = None
        self.param_v2 = True
        self.errors: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self.connections = 0
        self.setpoints = 0
        self.log_packets = 0

    # -- bookkeeping --------------------------------------------------------------
    def error(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        if self.on_error is not None:
            self.on_error(kind, detail)

    def _safe_get(self, p: Parameter) -> float:
        try:
            return float(p.get())
        except Exception as exc:  # the bridge is foreign code
            self.error("bridge_get", f"{p.name}: {exc!r}")
            return 0.0

    # -- dispatch -----------------------------------------------------------------
    def handle(self, pk: Packet, addr: Address, now: float) -> list[Reply]:
        handler = _HANDLERS.get(pk.port)
        if handler is None:
            self.error("unknown_port", f"port {pk.port} channel {pk.channel} from {addr}")
            return []
        out = handler(self, pk, addr, now)
        return [(addr, build_packet(port, ch, payload)) for port, ch, payload in out]

    def handle_null(self, datagram: bytes, addr: Address) -> list[Reply]:
        """A null packet: the one-byte scan probe gets a one-byte null reply."""
        if datagram == SCAN_PROBE:
            return [(addr, SCAN_PROBE)]
        self.ignored["null"] += 1
        return []

    # -- link control (15) ----------------------------------------------------------
    def _linkctrl(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:  # echo (cflib's 10 Hz latency ping)
            return [(Port.LINKCTRL, 0, pk.payload)]
        if pk.channel == 1:  # source: a new connection starts here
            self.new_connection(addr)
            return [(Port.LINKCTRL, 1, LINK_MAGIC.ljust(MAX_PAYLOAD, b"\0"))]
        self.ignored["linkctrl_sink"] += 1
        return []

    def new_connection(self, addr: Address) -> None:
        self.client = addr
        self.connections += 1
        self.blocks.reset()

    # -- platform (13) ------------------------------------------------------------
    def _platform(self, pk: Packet, addr: Address, now: float):
        if pk.channel != 1:
            self.ignored[f"platform_{pk.channel}"] += 1
            return []
        if not pk.payload:
            self.error("truncated", "platform version request without a command")
            return []
        cmd = pk.payload[0]
        if cmd == 0:
            return [(Port.PLATFORM, 1, bytes((0, self.config.protocol_version & 0xFF)))]
        if cmd == 1:
            name = self.config.firmware_version.encode("ascii", "replace")[: MAX_PAYLOAD - 1]
            return [(Port.PLATFORM, 1, bytes((1,)) + name)]
        self.error("unknown_command", f"platform version command {cmd}")
        return []

    # -- TOC (shared by log 5:0 and param 2:0) ----------------------------------------
    def _toc(self, toc: Toc, port: int, payload: bytes):
        if not payload:
            self.error("truncated", f"port {port} TOC request without a command")
            return []
        cmd = payload[0]
        if cmd == CMD_TOC_INFO_V2:
            if toc.kind == "param":
                self.param_v2 = True
            return [(port, 0, toc.info_v2())]
        if cmd == CMD_TOC_ITEM_V2:
            index = read_u16(payload, 1)
            if index is None:
                self.error("truncated", f"port {port} TOC item request without an id")
                return [(port, 0, bytes((CMD_TOC_ITEM_V2,)))]
            if index >= len(toc):
                self.error("bad_toc_index", f"{toc.kind} TOC index {index} of {len(toc)}")
            return [(port, 0, toc.item_v2(index))]
        if cmd == CMD_TOC_INFO_V1:
            if toc.kind == "param":
                self.param_v2 = False
            return [(port, 0, toc.info_v1())]
        if cmd == CMD_TOC_ITEM_V1:
            index = payload[1] if len(payload) > 1 else 0
            return [(port, 0, toc.item_v1(index))]
        self.error("unknown_command", f"port {port} TOC command {cmd}")
        return []

    # -- log (5) -------------------------------------------------------------------
    def _log(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:
            return self._toc(self.log_toc, Port.LOG, pk.payload)
        if pk.channel != 1:
            self.ignored[f"log_{pk.channel}"] += 1
            return []
        p = pk.payload
        if not p:
            self.error("truncated", "log control packet without a command")
            return []
        cmd = p[0]
        if cmd == LOG_RESET:
            self.blocks.reset()
            return [(Port.LOG, 1, bytes((LOG_RESET, 0, 0)))]
        if len(p) < 2:
            self.error("truncated", f"log control command {cmd} without a block id")
            return [(Port.LOG, 1, bytes((cmd, 0, lb.EINVAL)))]
        block = p[1]
        err = self._log_control(cmd, block, p, addr, now)
        if err != lb.OK:
            self.error(f"log_err_{err}", f"log command {cmd} block {block}: error {err}")
        return [(Port.LOG, 1, bytes((cmd, block, err)))]

    def _log_control(self, cmd: int, block: int, p: bytes, addr: Address, now: float) -> int:
        if cmd in (LOG_CREATE_V2, LOG_CREATE_V1):
            entries = lb.parse_entries(p[2:], v2=cmd == LOG_CREATE_V2)
            return self.blocks.create(block, entries, addr)
        if cmd in (LOG_APPEND_V2, LOG_APPEND_V1):
            return self.blocks.append(block, lb.parse_entries(p[2:], v2=cmd == LOG_APPEND_V2))
        if cmd == LOG_START:
            if len(p) < 3:
                return lb.EINVAL
            return self.blocks.start(block, p[2] * 10, now)
        if cmd == LOG_START_V2:
            period = read_u16(p, 2)
            return lb.EINVAL if period is None else self.blocks.start(block, period, now)
        if cmd == LOG_STOP:
            return self.blocks.stop(block)
        if cmd == LOG_DELETE:
            return self.blocks.delete(block)
        return lb.ENOEXEC

    def next_log_due(self) -> float | None:
        return self.blocks.next_due()

    def due_log_packets(self, now: float) -> list[Reply]:
        out = []
        due = self.blocks.pop_due(now)
        if not due:
            return out
        try:
            t_ms = int(self.bridge.time_ms())
        except Exception as exc:
            self.error("bridge_time", repr(exc))
            t_ms = 0
        for block in due:
            if block.owner is None:
                continue
            payload, failures = lb.sample_block(block, self._log_getters, t_ms)
            if failures:
                self.error("bridge_get", f"{failures} log getters raised in block {block.block_id}")
            block.packets_sent += 1
            self.log_packets += 1
            out.append((block.owner, build_packet(Port.LOG, 2, payload)))
        return out

    # -- param (2) -------------------------------------------------------------------
    def _param(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:
            return self._toc(self.param_toc, Port.PARAM, pk.payload)
        if pk.channel == 1:
            return self._param_read(pk.payload)
        if pk.channel == 2:
            return self._param_write(pk.payload)
        return self._param_misc(pk.payload)

    def _id_width(self) -> int:
        return 2 if self.param_v2 else 1

    def _read_id(self, payload: bytes) -> int | None:
        return read_u16(payload, 0) if self.param_v2 else (payload[0] if payload else None)

    def _value_bytes(self, index: int) -> bytes:
        return pack_value(self.param_toc.entries[index].ctype, self._safe_get(self.params[index]))

    def _param_read(self, payload: bytes):
        var_id = self._read_id(payload)
        if var_id is None:
            self.error("truncated", "param read without an id")
            return []
        id_bytes = payload[: self._id_width()]
        if var_id >= len(self.params):
            self.error("param_unknown_id", f"param read of id {var_id}")
            return [(Port.PARAM, 1, id_bytes + bytes((lb.ENOENT,)))]
        if self.param_v2:
            return [(Port.PARAM, 1, id_bytes + b"\0" + self._value_bytes(var_id))]
        return [(Port.PARAM, 1, id_bytes + self._value_bytes(var_id))]

    def _param_write(self, payload: bytes):
        var_id = self._read_id(payload)
        if var_id is None:
            self.error("truncated", "param write without an id")
            return []
        width = self._id_width()
        id_bytes = payload[:width]
        if var_id >= len(self.params):
            self.error("param_unknown_id", f"param write to id {var_id}")
            return [(Port.PARAM, 2, id_bytes + bytes((lb.ENOENT,)))]
        param, entry = self.params[var_id], self.param_toc.entries[var_id]
        value = unpack_value(entry.ctype, payload[width:])
        # A write that does not take (read-only, NaN/inf, out of range, a setter that
        # raised) is answered with the value that stands, so a client waiting for the echo
        # is released and learns the truth: cflib stores the value a 2:2 reply carries and
        # calls its callbacks with it. The firmware's [id, errno] reply cannot serve here:
        # cflib decodes every 2:2 reply as a value, raises on the short packet and never
        # releases its param queue; and it stays silent on a read-only write, which would
        # stall the queue for good. Set-by-name (2:3) has a status byte and gets the errno.
        # Unknown ids get the firmware's [id, ENOENT] reply above.
        if param.set is None:
            self.error("param_read_only", f"write to read-only param {param.name}")
            return [(Port.PARAM, 2, id_bytes + self._value_bytes(var_id))]
        if value is None:
            self.error("truncated", f"param write to {param.name} without a full value")
            return [(Port.PARAM, 2, id_bytes + self._value_bytes(var_id))]
        if self._refuse(param, value):  # answered with the value that stands, as above
            return [(Port.PARAM, 2, id_bytes + self._value_bytes(var_id))]
        try:
            param.set(value)
        except Exception as exc:
            self.error("param_setter", f"{param.name} = {value!r}: {exc!r}")
            return [(Port.PARAM, 2, id_bytes + self._value_bytes(var_id))]
        return [(Port.PARAM, 2, payload[: width + entry.ctype.size])]

    def _refuse(self, param: Parameter, value: float) -> int:
        """0 if ``param`` may take ``value``; else the errno (EINVAL for NaN/inf, ERANGE
        outside its range), counted as ``param_rejected``. The value stays."""
        if param.accepts(value):
            return 0
        err = lb.EINVAL if not math.isfinite(value) else ERANGE
        self.error(
            "param_rejected",
            f"{param.name} = {value!r} refused: outside [{param.lo:g}, {param.hi:g}]",
        )
        return err

    def _param_misc(self, payload: bytes):
        if not payload:
            self.error("truncated", "param misc packet without a command")
            return []
        cmd = payload[0]
        if cmd == MISC_SETBYNAME:
            return self._set_by_name(payload)
        if cmd == MISC_VALUE_UPDATED:
            self.ignored["param_value_updated_uplink"] += 1
            return []
        var_id = read_u16(payload, 1)
        if var_id is None:
            self.error("truncated", f"param misc command {cmd} without an id")
            return []
        head = payload[:3]
        known = var_id < len(self.params)
        if cmd in (MISC_EXTENDED_V1, MISC_EXTENDED_V2) or cmd in MISC_PERSISTENT:
            return [(Port.PARAM, 3, head + bytes((lb.ENOENT,)))]  # nothing is extended
        if cmd in (MISC_DEFAULT_V1, MISC_DEFAULT_V2):
            if not known:
                self.error("param_unknown_id", f"default value of id {var_id}")
                return [(Port.PARAM, 3, head + bytes((lb.ENOENT,)))]
            value = pack_value(self.param_toc.entries[var_id].ctype, self._defaults[var_id])
            status = b"\0" if cmd == MISC_DEFAULT_V2 else b""
            return [(Port.PARAM, 3, head + status + value)]
        self.error("unknown_command", f"param misc command {cmd}")
        return []

    def _set_by_name(self, payload: bytes):
        parts = payload[1:].split(b"\0", 2)
        if len(parts) < 3 or not parts[2]:
            self.error("truncated", "param set-by-name without group, name and type")
            return []
        group, name, rest = parts
        head = payload[: 1 + len(group) + 1 + len(name) + 1]
        index = self.param_toc.index_of(f"{group.decode('latin-1')}.{name.decode('latin-1')}")
        if index is None:
            return [(Port.PARAM, 3, head + bytes((lb.ENOENT,)))]
        entry, param = self.param_toc.entries[index], self.params[index]
        if rest[0] != entry.ctype.param_code:
            return [(Port.PARAM, 3, head + bytes((lb.EINVAL,)))]
        value = unpack_value(entry.ctype, rest[1:])
        if param.set is None:
            return [(Port.PARAM, 3, head + bytes((EACCES,)))]
        if value is None:
            return [(Port.PARAM, 3, head + bytes((lb.EINVAL,)))]
        refused = self._refuse(param, value)
        if refused:
            return [(Port.PARAM, 3, head + bytes((refused,)))]
        try:
            param.set(value)
        except Exception as exc:
            self.error("param_setter", f"{param.name} = {value!r}: {exc!r}")
            return [(Port.PARAM, 3, head + bytes((lb.EINVAL,)))]
        return [(Port.PARAM, 3, head + b"\0")]

    def param_update_packet(self, name: str) -> Reply | None:
        """The peer-initiated 2:3 ``[01, id u16, value]`` for ``name``, to the client."""
        index = self.param_toc.index_of(name)
        if index is None:
            raise KeyError(f"'{name}' is not in the param TOC; known: {len(self.params)} params")
        if self.client is None:
            return None
        payload = bytes((MISC_VALUE_UPDATED,)) + struct.pack("<H", index)
        return self.client, build_packet(Port.PARAM, 3, payload + self._value_bytes(index))

    # -- memory (4) ------------------------------------------------------------------
    def _mem(self, pk: Packet, addr: Address, now: float):
        p = pk.payload
        if not p:
            self.error("truncated", f"mem channel {pk.channel} packet without a command")
            return []
        if pk.channel == 0:
            if p[0] == 1:
                return [(Port.MEM, 0, bytes((1, 0)))]  # no memories
            if p[0] == 2:
                return [(Port.MEM, 0, p[:2])]  # details of a memory that does not exist
            self.error("unknown_command", f"mem info command {p[0]}")
            return []
        if pk.channel in (1, 2) and len(p) >= 5:
            return [(Port.MEM, pk.channel, p[:5] + bytes((lb.ENOENT,)))]
        self.error("truncated" if pk.channel in (1, 2) else "unknown_command", f"mem {p!r}")
        return []

    # -- commanders (3, 7) ------------------------------------------------------------
    def _commander(self, pk: Packet, addr: Address, now: float):
        if pk.channel != 0:
            self.ignored[f"commander_{pk.channel}"] += 1
            return []
        sp = parse_rpyt(pk.payload)
        if sp is None:
            self.error("truncated", f"RPYT setpoint of {len(pk.payload)} bytes, needs 14")
            return []
        self.setpoints += 1
        try:
            self.bridge.on_setpoint(sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
        except Exception as exc:
            self.error("bridge_setpoint", repr(exc))
        return []

    def _generic(self, pk: Packet, addr: Address, now: float):
        if pk.channel != 0:
            self.ignored[f"generic_{pk.channel}"] += 1
            return []
        if not pk.payload:
            self.error("truncated", "generic setpoint without a type")
            return []
        self.setpoints += 1
        try:
            self.bridge.on_generic_setpoint(pk.payload[0], pk.payload[1:])
        except Exception as exc:
            self.error("bridge_setpoint", repr(exc))
        return []

    # -- supervisor (9) and the ports that only listen --------------------------------
    def _supervisor(self, pk: Packet, addr: Address, now: float):
        p = pk.payload
        if pk.channel == 0 and p[:1] == bytes((SUPERVISOR_GET_STATE,)):
            bits = struct.pack("<H", self.config.supervisor_bits & 0xFFFF)
            return [(Port.SUPERVISOR, 0, bytes((0x80 | SUPERVISOR_GET_STATE,)) + bits)]
        if pk.channel == 1 and p[:1] == bytes((SUPERVISOR_ARM,)):
            armed = p[1] if len(p) > 1 else 0
            return [(Port.SUPERVISOR, 1, bytes((0x80 | SUPERVISOR_ARM, 1, 1 if armed else 0)))]
        if pk.channel == 1 and p[:1] == bytes((SUPERVISOR_RECOVER,)):
            return [(Port.SUPERVISOR, 1, bytes((0x80 | SUPERVISOR_RECOVER, 1, 1)))]
        self.ignored[f"supervisor_{pk.channel}"] += 1
        return []

    def _listen_only(self, pk: Packet, addr: Address, now: float):
        self.ignored[f"port_{pk.port}"] += 1
        return []


_HANDLERS = {
    Port.LINKCTRL: CrtpService._linkctrl,
    Port.PLATFORM: CrtpService._platform,
    Port.LOG: CrtpService._log,
    Port.PARAM: CrtpService._param,
    Port.MEM: CrtpService._mem,
    Port.COMMANDER: CrtpService._commander,
    Port.COMMANDER_GENERIC: CrtpService._generic,
    Port.SUPERVISOR: CrtpService._supervisor,
    Port.CONSOLE: CrtpService._listen_only,
    Port.LOCALIZATION: CrtpService._listen_only,
    Port.SETPOINT_HL: CrtpService._listen_only,
}
