"""Tables of contents (TOC) for the log and param ports, and the value types they carry.

The firmware numbers its log and param variables 0..n-1 and describes each one by a type
byte and ``group\\0name\\0``. A client downloads the TOC once and caches it under the TOC's
CRC32 alone, in a cache it shares between the log and the param TOC. So the CRC here is
chained over every entry (type byte and names), exactly the information the client caches,
and seeded differently for the log and the param TOC so the two can never collide.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

TocKind = Literal["log", "param"]

# len(group) + len(name) + 2 must fit the 26 bytes a V2 TOC item reply leaves for names.
MAX_NAMES_LEN = 26
PARAM_READ_ONLY = 0x40
PARAM_EXTENDED = 0x10
LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128

CMD_TOC_ITEM_V1 = 0
CMD_TOC_INFO_V1 = 1
CMD_TOC_ITEM_V2 = 2
CMD_TOC_INFO_V2 = 3


class TocError(ValueError):
    """A log or param variable cannot be put in a TOC (bad name, bad type, duplicate)."""


@dataclass(frozen=True, slots=True)
class CType:
    """A C value type as the firmware stores it."""

    name: str
    log_code: int
    param_code: int
    fmt: str  # struct format, little-endian
    size: int
    is_float: bool
    lo: float
    hi: float


def _int_type(
    name: str, log_code: int, param_code: int, fmt: str, bits: int, signed: bool
) -> CType:
    lo = -(2 ** (bits - 1)) if signed else 0
    hi = 2 ** (bits - 1) - 1 if signed else 2**bits - 1
    return CType(name, log_code, param_code, fmt, bits // 8, False, lo, hi)


CTYPES: dict[str, CType] = {
    t.name: t
    for t in (
        _int_type("uint8_t", 0x01, 0x08, "<B", 8, False),
        _int_type("uint16_t", 0x02, 0x09, "<H", 16, False),
        _int_type("uint32_t", 0x03, 0x0A, "<I", 32, False),
        _int_type("int8_t", 0x04, 0x00, "<b", 8, True),
        _int_type("int16_t", 0x05, 0x01, "<h", 16, True),
        _int_type("int32_t", 0x06, 0x02, "<i", 32, True),
        CType("float", 0x07, 0x06, "<f", 4, True, -3.4028234663852886e38, 3.4028234663852886e38),
        CType("FP16", 0x08, 0x05, "<e", 2, True, -65504.0, 65504.0),
    )
}
LOG_CODES: dict[int, CType] = {t.log_code: t for t in CTYPES.values()}
PARAM_CODES: dict[int, CType] = {t.param_code: t for t in CTYPES.values()}


def ctype_named(name: str) -> CType:
    try:
        return CTYPES[name]
    except KeyError:
        allowed = ", ".join(CTYPES)
        raise TocError(f"unknown C type '{name}'; allowed: {allowed}") from None


def pack_value(ctype: CType, value: float) -> bytes:
    """Pack ``value`` as ``ctype``, as a C cast would, but saturating instead of wrapping.

    Integers truncate toward zero and saturate at the type's range; NaN becomes 0.
    Floats beyond the type's range become +/-inf. Never raises for a finite or
    non-finite float or an int.
    """
    v = float(value)
    if ctype.is_float:
        if math.isfinite(v) and not (ctype.lo <= v <= ctype.hi):
            v = math.copysign(math.inf, v)
        return struct.pack(ctype.fmt, v)
    if math.isnan(v):
        n = 0
    elif v >= ctype.hi:
        n = int(ctype.hi)
    elif v <= ctype.lo:
        n = int(ctype.lo)
    else:
        n = int(v)  # truncates toward zero
    return struct.pack(ctype.fmt, n)


def unpack_value(ctype: CType, data: bytes) -> float | None:
    """The value at the start of ``data``, or None if ``data`` is too short."""
    if len(data) < ctype.size:
        return None
    return struct.unpack_from(ctype.fmt, data)[0]


@dataclass(frozen=True, slots=True)
class TocEntry:
    group: str
    name: str
    ctype: CType
    read_only: bool = False
    persistent: bool = False  # a param with PARAM_PERSISTENT: flagged extended in the TOC

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


def split_name(full_name: str) -> tuple[str, str]:
    """``"group.name"`` into its parts, checked against what the CRTP TOC can carry."""
    parts = full_name.split(".")
    if len(parts) != 2 or not parts[0] or not parts[1]:
        raise TocError(f"variable name '{full_name}' must be 'group.name' with exactly one dot")
    group, name = parts
    for part in parts:
        if not part.isascii() or not part.isprintable():
            raise TocError(f"variable name '{full_name}' must be printable ASCII")
    if len(group) + len(name) + 2 > MAX_NAMES_LEN:
        raise TocError(
            f"variable name '{full_name}' is too long: len(group) + len(name) + 2 = "
            f"{len(group) + len(name) + 2} > {MAX_NAMES_LEN}; shorten the group or the name"
        )
    return group, name


@dataclass(frozen=True)
class Toc:
    """An immutable TOC: the entries in id order and the CRC a client caches it under."""

    kind: TocKind
    entries: tuple[TocEntry, ...]
    crc: int

    def __len__(self) -> int:
        return len(self.entries)

    def type_byte(self, index: int) -> int:
        e = self.entries[index]
        if self.kind == "log":
            return e.ctype.log_code
        extended = PARAM_EXTENDED if e.persistent else 0
        return e.ctype.param_code | (PARAM_READ_ONLY if e.read_only else 0) | extended

    def _names(self, index: int) -> bytes:
        e = self.entries[index]
        return e.group.encode("ascii") + b"\0" + e.name.encode("ascii") + b"\0"

    def info_v2(self) -> bytes:
        """Reply payload to ``[03]``: count u16, crc u32 (+ max blocks, max ops for the log)."""
        body = bytes((CMD_TOC_INFO_V2,)) + struct.pack("<HI", len(self.entries), self.crc)
        if self.kind == "log":
            body += bytes((LOG_MAX_BLOCKS, LOG_MAX_OPS))
        return body

    def info_v1(self) -> bytes:
        count = min(len(self.entries), 255)
        body = bytes((CMD_TOC_INFO_V1,)) + struct.pack("<BI", count, self.crc)
        if self.kind == "log":
            body += bytes((LOG_MAX_BLOCKS, LOG_MAX_OPS))
        return body

    def item_v2(self, index: int) -> bytes:
        """Reply payload to ``[02, id u16]``; just ``[02]`` for an id past the end."""
        if not 0 <= index < len(self.entries):
            return bytes((CMD_TOC_ITEM_V2,))
        head = bytes((CMD_TOC_ITEM_V2,)) + struct.pack("<H", index)
        return head + bytes((self.type_byte(index),)) + self._names(index)

    def item_v1(self, index: int) -> bytes:
        if not 0 <= index < min(len(self.entries), 256):
            return bytes((CMD_TOC_ITEM_V1,))
        return bytes((CMD_TOC_ITEM_V1, index, self.type_byte(index))) + self._names(index)

    def index_of(self, full_name: str) -> int | None:
        for i, e in enumerate(self.entries):
            if e.full_name == full_name:
                return i
        return None


_CRC_SEED: dict[str, bytes] = {"log": b"nanoflie/crtp/log-toc", "param": b"nanoflie/crtp/param-toc"}


def toc_crc(kind: TocKind, type_bytes: Sequence[int], names: Sequence[tuple[str, str]]) -> int:
    """CRC32 chained over entries: crc_i = crc32(crc_{i-1} LE || type || group\\0name)."""
    crc = zlib.crc32(_CRC_SEED[kind])
    for type_byte, (group, name) in zip(type_bytes, names, strict=True):
        buf = struct.pack("<IB", crc, type_byte) + group.encode("ascii") + b"\0"
        crc = zlib.crc32(buf + name.encode("ascii"))
    return crc


def build_toc(kind: TocKind, variables: Sequence[tuple]) -> Toc:
    """A TOC from ``(full_name, ctype_name, read_only[, persistent])`` in id order. Raises
    TocError."""
    entries: list[TocEntry] = []
    seen: set[str] = set()
    for full_name, ctype_name, read_only, *rest in variables:
        persistent = bool(rest[0]) if rest else False
        group, name = split_name(full_name)
        if full_name in seen:
            raise TocError(f"duplicate {kind} variable '{full_name}'; names must be unique")
        seen.add(full_name)
        ctype = ctype_named(ctype_name)
        if kind == "log" and (read_only or persistent):
            raise TocError(f"log variable '{full_name}' cannot be read-only or persistent")
        entries.append(TocEntry(group, name, ctype, read_only, persistent))
    if len(entries) > 0xFFFF:
        raise TocError(f"{kind} TOC has {len(entries)} entries; at most 65535 fit a V2 TOC")
    toc = Toc(kind, tuple(entries), 0)
    type_bytes = [toc.type_byte(i) for i in range(len(entries))]
    crc = toc_crc(kind, type_bytes, [(e.group, e.name) for e in entries])
    return Toc(kind, toc.entries, crc)
