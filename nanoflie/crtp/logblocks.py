"""Log blocks: what the firmware's ``log.c`` keeps per block, and when each one is due.

A block is a list of (TOC variable, fetch type) operations and a period. Commands return
the firmware's error codes (newlib errno values, which the client decodes): 0 on success,
``EEXIST`` for a block id in use, ``ENOMEM`` when blocks or operations run out, ``ENOENT``
for an unknown block or variable, ``E2BIG`` when the values would not fit 26 bytes.
Unlike the firmware, a create or append that fails is rolled back as a whole.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from nanoflie.crtp.packets import pack_timestamp24
from nanoflie.crtp.toc import (
    LOG_CODES,
    LOG_MAX_BLOCKS,
    LOG_MAX_OPS,
    CType,
    Toc,
    pack_value,
    unpack_value,
)

OK = 0
ENOENT = 2
E2BIG = 7
ENOEXEC = 8
ENOMEM = 12
EEXIST = 17
EINVAL = 22

LOG_MAX_LEN = 26
MAX_LAG_PERIODS = 5
MEMORY_VARIABLE_ID = 0xFFFF  # a raw-memory entry; the simulation has no memory to read


@dataclass(frozen=True, slots=True)
class LogOp:
    toc_index: int
    stored: CType
    fetch: CType


@dataclass
class LogBlock:
    block_id: int
    owner: tuple[str, int] | None
    ops: list[LogOp] = field(default_factory=list)
    period_s: float | None = None  # None: stopped
    next_due: float = 0.0
    packets_sent: int = 0

    def payload_len(self) -> int:
        return sum(op.fetch.size for op in self.ops)


def parse_entries(data: bytes, v2: bool) -> list[tuple[int, int]]:
    """(type byte, variable id) pairs of a create/append payload after ``[cmd, block]``."""
    width = 3 if v2 else 2
    out = []
    for k in range(len(data) // width):
        chunk = data[k * width : (k + 1) * width]
        var_id = (chunk[1] | (chunk[2] << 8)) if v2 else chunk[1]
        out.append((chunk[0], var_id))
    return out


class LogBlocks:
    """The block table of one connection. Not thread-safe: the peer's loop owns it."""

    def __init__(self, toc: Toc, max_blocks: int = LOG_MAX_BLOCKS, max_ops: int = LOG_MAX_OPS):
        self.toc = toc
        self.max_blocks = max_blocks
        self.max_ops = max_ops
        self.blocks: dict[int, LogBlock] = {}

    def ops_in_use(self) -> int:
        return sum(len(b.ops) for b in self.blocks.values())

    def create(self, block_id: int, entries: Sequence[tuple[int, int]], owner) -> int:
        if block_id in self.blocks:
            return EEXIST
        if len(self.blocks) >= self.max_blocks:
            return ENOMEM
        block = LogBlock(block_id, owner)
        err = self._append_ops(block, entries)
        if err == OK:
            self.blocks[block_id] = block
        return err

    def append(self, block_id: int, entries: Sequence[tuple[int, int]]) -> int:
        block = self.blocks.get(block_id)
        if block is None:
            return ENOENT
        return self._append_ops(block, entries)

    def _append_ops(self, block: LogBlock, entries: Sequence[tuple[int, int]]) -> int:
        new_ops: list[LogOp] = []
        length = block.payload_len()
        free_ops = self.max_ops - self.ops_in_use()
        for type_byte, var_id in entries:
            fetch = LOG_CODES.get(type_byte & 0x0F)
            if fetch is None:
                return EINVAL
            if length + fetch.size > LOG_MAX_LEN:
                return E2BIG
            if len(new_ops) >= free_ops:
                return ENOMEM
            if var_id == MEMORY_VARIABLE_ID or not 0 <= var_id < len(self.toc):
                return ENOENT
            new_ops.append(LogOp(var_id, self.toc.entries[var_id].ctype, fetch))
            length += fetch.size
        block.ops.extend(new_ops)
        return OK

    def start(self, block_id: int, period_ms: int, now: float) -> int:
        """Start (or re-period) a block. Period 0 sends it once, at once."""
        block = self.blocks.get(block_id)
        if block is None:
            return ENOENT
        if period_ms <= 0:
            block.period_s = 0.0
            block.next_due = now
        else:
            block.period_s = period_ms / 1000.0
            block.next_due = now + block.period_s
        return OK

    def stop(self, block_id: int) -> int:
        block = self.blocks.get(block_id)
        if block is None:
            return ENOENT
        block.period_s = None
        return OK

    def delete(self, block_id: int) -> int:
        if self.blocks.pop(block_id, None) is None:
            return ENOENT
        return OK

    def reset(self) -> None:
        self.blocks.clear()

    def next_due(self) -> float | None:
        dues = [b.next_due for b in self.blocks.values() if b.period_s is not None]
        return min(dues) if dues else None

    def pop_due(self, now: float) -> list[LogBlock]:
        """Blocks due at ``now``; their schedules advance on an absolute grid (no drift).

        A block that fell behind by more than ``MAX_LAG_PERIODS`` periods (a stalled
        loop) skips the missed ticks instead of sending them in a burst.
        """
        due = []
        for block in self.blocks.values():
            if block.period_s is None or block.next_due > now:
                continue
            due.append(block)
            if block.period_s == 0.0:
                block.period_s = None  # single shot
                continue
            block.next_due += block.period_s
            if block.next_due < now - MAX_LAG_PERIODS * block.period_s:
                block.next_due = now + block.period_s
        return due


def sample_block(
    block: LogBlock, getters: Sequence[Callable[[], float]], time_ms: int
) -> tuple[bytes, int]:
    """The 5:2 payload ``[block, ts24, values...]`` and how many getters raised."""
    parts = [bytes((block.block_id & 0xFF,)), pack_timestamp24(time_ms)]
    failures = 0
    for op in block.ops:
        try:
            raw = float(getters[op.toc_index]())
        except Exception:  # a broken getter must not kill the stream
            raw = 0.0
            failures += 1
        stored = unpack_value(op.stored, pack_value(op.stored, raw))
        parts.append(pack_value(op.fetch, stored if stored is not None else 0.0))
    return b"".join(parts), failures


MAX_LOG_CLIENTS = 8  # block tables kept at once (one per client address)
LOG_CLIENT_EXPIRY_S = 3.0  # a client silent this long has closed its link (cflib pings at 10 Hz)


class ClientLogBlocks:
    """One :class:`LogBlocks` table per client address: every cflib numbers its blocks from
    0 and resets the log on connect, so a second client's connect must not end the first
    one's stream. At most ``max_clients`` tables; a table whose client has been silent for
    ``expiry_s`` goes, and a new client beyond the limit replaces the one silent longest."""

    def __init__(self, toc: Toc, max_clients: int = MAX_LOG_CLIENTS,
                 expiry_s: float = LOG_CLIENT_EXPIRY_S):
        self.toc = toc
        self.max_clients = max_clients
        self.expiry_s = expiry_s
        self.tables: dict[tuple[str, int], LogBlocks] = {}
        self._heard: dict[tuple[str, int], float] = {}

    def heard(self, addr: tuple[str, int], now: float) -> None:
        if addr in self.tables:
            self._heard[addr] = now

    def table(self, addr: tuple[str, int], now: float) -> LogBlocks:
        """``addr``'s table, made on first use."""
        table = self.tables.get(addr)
        if table is None:
            if len(self.tables) >= self.max_clients:
                self.drop(min(self._heard, key=self._heard.__getitem__))
            table = self.tables[addr] = LogBlocks(self.toc)
        self._heard[addr] = now
        return table

    def drop(self, addr: tuple[str, int]) -> None:
        self.tables.pop(addr, None)
        self._heard.pop(addr, None)

    def expire(self, now: float) -> None:
        for addr in [a for a, t in self._heard.items() if now - t > self.expiry_s]:
            self.drop(addr)

    def all_blocks(self) -> list[LogBlock]:
        return [b for table in self.tables.values() for b in table.blocks.values()]

    def next_due(self) -> float | None:
        dues = [d for d in (t.next_due() for t in self.tables.values()) if d is not None]
        return min(dues) if dues else None

    def pop_due(self, now: float) -> list[LogBlock]:
        self.expire(now)
        return [b for table in self.tables.values() for b in table.pop_due(now)]
