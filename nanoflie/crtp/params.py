"""The param port (CRTP port 2, channels 1 to 3), as ``param_logic.c`` serves it.

Channel 1 reads, 2 writes, 3 carries the misc commands: set by name, value updated (downlink
only), extended type, persistent store / get state / clear, default value. Reads and writes
use a 2-byte id after a V2 TOC request and a 1-byte id after a V1 one.

Persistent params (``PARAM_PERSISTENT``) carry the extended flag (0x10) in their TOC type
byte; their extended type is 1. Store keeps the value that stands in the simulated EEPROM
(for the peer's lifetime), get state answers ``[cmd, id, stored?, default, stored value]``,
clear forgets it. The EEPROM starts empty, so nothing is applied at boot.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence

from nanoflie.crtp import logblocks as lb
from nanoflie.crtp.bridge import Parameter
from nanoflie.crtp.packets import read_u16
from nanoflie.crtp.toc import Toc, build_toc, pack_value, unpack_value

EACCES = 13
ERANGE = 34
MISC_SETBYNAME, MISC_VALUE_UPDATED = 0, 1
MISC_EXTENDED_V1, MISC_DEFAULT_V1, MISC_EXTENDED_V2, MISC_DEFAULT_V2 = 2, 6, 7, 8
MISC_PERSISTENT_STORE, MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR = 3, 4, 5
MISC_PERSISTENT = (MISC_PERSISTENT_STORE, MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR)
EXTENDED_PERSISTENT = 1

Out = list[tuple[int, bytes]]  # (channel, payload)


class ParamPort:
    """Param state of one simulated Crazyflie: the TOC, the defaults, the simulated EEPROM.

    ``error(kind, detail)`` reports a problem; ``refuse(kind)`` is called for a write the
    session policy refuses, after which the write is answered as a refused one.
    """

    def __init__(self, params: Sequence[Parameter], error: Callable[[str, str], None]):
        self.params = list(params)
        self.error = error
        self.toc: Toc = build_toc(
            "param", [(p.name, p.ctype, p.read_only, p.persistent) for p in self.params]
        )
        self.defaults = [self._safe_get(p) for p in self.params]
        self.stored: dict[int, bytes] = {}  # the simulated EEPROM: id -> packed value
        self.v2 = True

    def _safe_get(self, p: Parameter) -> float:
        try:
            return float(p.get())
        except Exception as exc:  # the bridge is foreign code
            self.error("bridge_get", f"{p.name}: {exc!r}")
            return 0.0

    def value_bytes(self, index: int) -> bytes:
        return pack_value(self.toc.entries[index].ctype, self._safe_get(self.params[index]))

    def _default_bytes(self, index: int) -> bytes:
        return pack_value(self.toc.entries[index].ctype, self.defaults[index])

    def _id_width(self) -> int:
        return 2 if self.v2 else 1

    def _read_id(self, payload: bytes) -> int | None:
        return read_u16(payload, 0) if self.v2 else (payload[0] if payload else None)

    # -- channel 1 -------------------------------------------------------------------
    def read(self, payload: bytes) -> Out:
        var_id = self._read_id(payload)
        if var_id is None:
            self.error("truncated", "param read without an id")
            return []
        id_bytes = payload[: self._id_width()]
        if var_id >= len(self.params):
            self.error("param_unknown_id", f"param read of id {var_id}")
            return [(1, id_bytes + bytes((lb.ENOENT,)))]
        if self.v2:
            return [(1, id_bytes + b"\0" + self.value_bytes(var_id))]
        return [(1, id_bytes + self.value_bytes(var_id))]

    # -- channel 2 -------------------------------------------------------------------
    def write(self, payload: bytes, allowed: bool = True) -> Out:
        var_id = self._read_id(payload)
        if var_id is None:
            self.error("truncated", "param write without an id")
            return []
        width = self._id_width()
        id_bytes = payload[:width]
        if var_id >= len(self.params):
            self.error("param_unknown_id", f"param write to id {var_id}")
            return [(2, id_bytes + bytes((lb.ENOENT,)))]
        param, entry = self.params[var_id], self.toc.entries[var_id]
        value = unpack_value(entry.ctype, payload[width:])
        # A write that does not take (read-only, NaN/inf, out of range, a setter that
        # raised, a client that does not own the session) is answered with the value that
        # stands, so a client waiting for the echo is released and learns the truth: cflib
        # stores the value a 2:2 reply carries and calls its callbacks with it. The
        # firmware's [id, errno] reply cannot serve here: cflib decodes every 2:2 reply as a
        # value, raises on the short packet and never releases its param queue; and it
        # stays silent on a read-only write, which would stall the queue for good.
        # Set-by-name (2:3) has a status byte and gets the errno.
        stands = [(2, id_bytes + self.value_bytes(var_id))]
        if not allowed:
            return stands
        if param.set is None:
            self.error("param_read_only", f"write to read-only param {param.name}")
            return stands
        if value is None:
            self.error("truncated", f"param write to {param.name} without a full value")
            return stands
        if self._refuse(param, value):
            return stands
        try:
            param.set(value)
        except Exception as exc:
            self.error("param_setter", f"{param.name} = {value!r}: {exc!r}")
            return stands
        return [(2, payload[: width + entry.ctype.size])]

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

    # -- channel 3 -------------------------------------------------------------------
    def misc(self, payload: bytes, allowed: bool = True) -> Out:
        if not payload:
            self.error("truncated", "param misc packet without a command")
            return []
        cmd = payload[0]
        if cmd == MISC_SETBYNAME:
            return self._set_by_name(payload, allowed)
        if cmd == MISC_VALUE_UPDATED:
            return []
        var_id = read_u16(payload, 1)
        if var_id is None:
            self.error("truncated", f"param misc command {cmd} without an id")
            return []
        head = payload[:3]
        if var_id >= len(self.params):
            self.error("param_unknown_id", f"param misc command {cmd} for id {var_id}")
            return [(3, head + bytes((lb.ENOENT,)))]
        if cmd in (MISC_EXTENDED_V1, MISC_EXTENDED_V2):
            if not self.toc.entries[var_id].persistent:
                return [(3, head + bytes((lb.ENOENT,)))]
            body = b"\0" if cmd == MISC_EXTENDED_V2 else b""
            return [(3, head + body + bytes((EXTENDED_PERSISTENT,)))]
        if cmd in MISC_PERSISTENT:
            return [(3, self._persistent(cmd, var_id, head, allowed))]
        if cmd in (MISC_DEFAULT_V1, MISC_DEFAULT_V2):
            if self.params[var_id].read_only:  # the firmware: read-only params have none
                return [(3, head + bytes((lb.ENOENT,)))]
            status = b"\0" if cmd == MISC_DEFAULT_V2 else b""
            return [(3, head + status + self._default_bytes(var_id))]
        self.error("unknown_command", f"param misc command {cmd}")
        return []

    def _persistent(self, cmd: int, var_id: int, head: bytes, allowed: bool) -> bytes:
        persistent = self.toc.entries[var_id].persistent
        if cmd == MISC_PERSISTENT_GET_STATE:
            stored = self.stored.get(var_id)
            flag = b"\1" if stored is not None else b"\0"
            return head + flag + self._default_bytes(var_id) + (stored or b"")
        if not allowed or not persistent:
            return head + bytes((lb.ENOENT,))
        if cmd == MISC_PERSISTENT_STORE:
            self.stored[var_id] = self.value_bytes(var_id)
        else:
            self.stored.pop(var_id, None)
        return head + b"\0"

    def _set_by_name(self, payload: bytes, allowed: bool) -> Out:
        parts = payload[1:].split(b"\0", 2)
        if len(parts) < 3 or not parts[2]:
            self.error("truncated", "param set-by-name without group, name and type")
            return []
        group, name, rest = parts
        head = payload[: 1 + len(group) + 1 + len(name) + 1]
        index = self.toc.index_of(f"{group.decode('latin-1')}.{name.decode('latin-1')}")
        if index is None:
            return [(3, head + bytes((lb.ENOENT,)))]
        entry, param = self.toc.entries[index], self.params[index]
        if rest[0] != entry.ctype.param_code:
            return [(3, head + bytes((lb.EINVAL,)))]
        value = unpack_value(entry.ctype, rest[1:])
        if param.set is None or not allowed:
            return [(3, head + bytes((EACCES,)))]
        if value is None:
            return [(3, head + bytes((lb.EINVAL,)))]
        refused = self._refuse(param, value)
        if refused:
            return [(3, head + bytes((refused,)))]
        try:
            param.set(value)
        except Exception as exc:
            self.error("param_setter", f"{param.name} = {value!r}: {exc!r}")
            return [(3, head + bytes((lb.EINVAL,)))]
        return [(3, head + b"\0")]

    def update_payload(self, name: str) -> bytes:
        """The peer-initiated 2:3 ``[01, id u16, value]`` for ``name``."""
        index = self.toc.index_of(name)
        if index is None:
            raise KeyError(f"'{name}' is not in the param TOC; known: {len(self.params)} params")
        head = bytes((MISC_VALUE_UPDATED,)) + struct.pack("<H", index)
        return head + self.value_bytes(index)
