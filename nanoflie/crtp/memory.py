"""The memory subsystem (CRTP port 4), as ``crtp_mem.c`` and ``mem.c`` serve it.

- Channel 0, info: ``[1]`` gets ``[1, count]``; ``[2, id]`` gets ``[2, id, type, size u32,
  serial (8 bytes, zeros)]``, the 8-byte serial the firmware pads for old clients. An id
  past the end gets ``[2, id]``, which cflib takes as "no more information".
- Channel 1, read: ``[id, addr u32, len]`` gets ``[id, addr u32, 0, data...]``, or
  ``[id, addr u32, EIO]`` when the memory refuses (out of range, unknown id).
- Channel 2, write: ``[id, addr u32, data...]`` gets ``[id, addr u32, 0]`` or ``EIO``.

The simulated Crazyflie lists the memories of its firmware that a client can use without
hardware: the high-level commander's trajectory memory (type ``MEM_TYPE_TRAJ``, 4096 bytes).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

EIO = 5
MEM_CMD_GET_NBR, MEM_CMD_GET_INFO = 1, 2
INFO, READ, WRITE = 0, 1, 2
SERIAL_LEN = 8
MAX_READ = 24  # 30 - the 6-byte header; cflib asks for 24 at most

# mem.h, MemoryType_t
MEM_TYPE_EEPROM, MEM_TYPE_OW, MEM_TYPE_LED12, MEM_TYPE_LOCO, MEM_TYPE_TRAJ = 0, 1, 0x10, 0x11, 0x12
MEM_TYPE_LH, MEM_TYPE_TESTER, MEM_TYPE_DECK_MEM = 0x14, 0x15, 0x19


@dataclass(frozen=True)
class Memory:
    """One memory: its type, size, and read/write callbacks (None: refused, as a handler
    without that function is)."""

    type: int
    size: Callable[[], int]
    read: Callable[[int, int], bytes | None] | None
    write: Callable[[int, bytes], bool] | None
    name: str = ""


@dataclass(frozen=True, slots=True)
class MemResult:
    reply: tuple[int, bytes] | None  # (channel, payload)
    problem: str | None = None
    kind: str = "mem_refused"  # the error kind of ``problem``


class MemoryPort:
    def __init__(self, memories: Sequence[Memory]):
        self.memories = list(memories)

    def handle(self, channel: int, p: bytes) -> MemResult:
        if channel == INFO:
            return self._info(p)
        if channel in (READ, WRITE) and len(p) < (6 if channel == READ else 5):
            return MemResult(None, f"memory {'read' if channel == READ else 'write'} of "
                             f"{len(p)} bytes is too short", "truncated")
        if channel == READ:
            return self._read(p)
        if channel == WRITE:
            return self._write(p)
        return MemResult(None, f"memory channel {channel} is not served", "unknown_command")

    def _info(self, p: bytes) -> MemResult:
        if not p:
            return MemResult(None, "memory info packet without a command", "truncated")
        if p[0] == MEM_CMD_GET_NBR:
            return MemResult((INFO, bytes((MEM_CMD_GET_NBR, len(self.memories)))))
        if p[0] == MEM_CMD_GET_INFO:
            if len(p) < 2:
                return MemResult(None, "memory details request without an id", "truncated")
            mem_id = p[1]
            if mem_id >= len(self.memories):
                return MemResult((INFO, p[:2]), f"details of memory {mem_id}: no such memory")
            m = self.memories[mem_id]
            body = struct.pack("<BI", m.type, _safe_size(m)) + bytes(SERIAL_LEN)
            return MemResult((INFO, bytes((MEM_CMD_GET_INFO, mem_id)) + body))
        return MemResult(None, f"memory info command {p[0]} is not served", "unknown_command")

    def _read(self, p: bytes) -> MemResult:
        mem_id, addr, length = p[0], struct.unpack_from("<I", p, 1)[0], p[5]
        head = p[:5]
        m = self.memories[mem_id] if mem_id < len(self.memories) else None
        if m is None or m.read is None or length > MAX_READ:
            return MemResult((READ, head + bytes((EIO,))), f"read of memory {mem_id} refused")
        data = m.read(addr, length)
        if data is None or len(data) != length:
            return MemResult((READ, head + bytes((EIO,))),
                             f"read of {length} bytes at {addr} from memory {mem_id}: out of range")
        return MemResult((READ, head + b"\0" + data))

    def _write(self, p: bytes) -> MemResult:
        mem_id, addr = p[0], struct.unpack_from("<I", p, 1)[0]
        head = p[:5]
        m = self.memories[mem_id] if mem_id < len(self.memories) else None
        if m is None or m.write is None:
            return MemResult((WRITE, head + bytes((EIO,))), f"write to memory {mem_id} refused")
        if not m.write(addr, bytes(p[5:])):
            return MemResult((WRITE, head + bytes((EIO,))),
                             f"write of {len(p) - 5} bytes at {addr} to memory {mem_id}: "
                             "out of range")
        return MemResult((WRITE, head + b"\0"))

    def refuse_write(self, p: bytes) -> tuple[int, bytes]:
        """The EIO reply to a write the session policy refuses."""
        return WRITE, (p[:5] + bytes(5))[:5] + bytes((EIO,))


def _safe_size(m: Memory) -> int:
    try:
        return int(m.size()) & 0xFFFFFFFF
    except Exception:
        return 0


def trajectory_memory(size: Callable[[], int], read: Callable[[int, int], bytes | None],
                      write: Callable[[int, bytes], bool]) -> Memory:
    return Memory(MEM_TYPE_TRAJ, size, read, write, "trajectory")
