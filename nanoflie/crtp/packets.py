"""CRTP packets as they travel over cflib's ``udp://`` driver: one datagram, one packet.

A packet is a header byte (port in bits 7:4, channel in bits 1:0; bits 3:2 are set by cflib
and ignored) followed by 0 to 30 payload bytes. Everything here is pure and never raises on
garbage: :func:`parse_packet` returns a :class:`ParseResult` with either a packet or the
kind of error, and the small readers return ``None`` when the payload is too short.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

Address = tuple[str, int]  # a client, as the UDP socket names it
Reply = tuple[Address, bytes]


MAX_PAYLOAD = 30
NULL_HEADER_MASK = 0xF3
LEGACY_BITS = 0x0C  # bits 3:2, which cflib always sets


class Port(IntEnum):
    CONSOLE = 0x0
    PARAM = 0x2
    COMMANDER = 0x3
    MEM = 0x4
    LOG = 0x5
    LOCALIZATION = 0x6
    COMMANDER_GENERIC = 0x7
    SETPOINT_HL = 0x8
    SUPERVISOR = 0x9
    PLATFORM = 0xD
    LINKCTRL = 0xF


class ParseError(IntEnum):
    """Why a datagram is not a usable CRTP packet."""

    EMPTY = 1
    OVERSIZE = 2


@dataclass(frozen=True, slots=True)
class Packet:
    port: int
    channel: int
    payload: bytes

    @property
    def header(self) -> int:
        return make_header(self.port, self.channel)


@dataclass(frozen=True, slots=True)
class ParseResult:
    """Either ``packet`` is set, or ``error`` says why not. ``is_null`` marks 0xF3 packets."""

    packet: Packet | None
    error: ParseError | None = None
    is_null: bool = False


def make_header(port: int, channel: int) -> int:
    """The header byte cflib would send: port, the legacy bits 3:2 set, channel."""
    return ((port & 0x0F) << 4) | LEGACY_BITS | (channel & 0x03)


def split_header(header: int) -> tuple[int, int]:
    """(port, channel) of a header byte; bits 3:2 are ignored, as cflib does."""
    return (header >> 4) & 0x0F, header & 0x03


def is_null_header(header: int) -> bool:
    return (header & NULL_HEADER_MASK) == NULL_HEADER_MASK


def parse_packet(datagram: bytes) -> ParseResult:
    """Parse one UDP datagram. Never raises."""
    if not datagram:
        return ParseResult(None, ParseError.EMPTY)
    if len(datagram) > MAX_PAYLOAD + 1:
        return ParseResult(None, ParseError.OVERSIZE)
    header = datagram[0]
    port, channel = split_header(header)
    return ParseResult(Packet(port, channel, bytes(datagram[1:])), None, is_null_header(header))


def build_packet(port: int, channel: int, payload: bytes = b"") -> bytes:
    """One datagram. A payload longer than 30 bytes is a programming error: ValueError."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(
            f"CRTP payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}; split the data"
        )
    return bytes((make_header(port, channel),)) + bytes(payload)


def read_u16(payload: bytes, offset: int) -> int | None:
    """Little-endian uint16 at ``offset``, or None if the payload is too short."""
    if offset < 0 or len(payload) < offset + 2:
        return None
    return payload[offset] | (payload[offset + 1] << 8)


def read_u8(payload: bytes, offset: int) -> int | None:
    if offset < 0 or len(payload) <= offset:
        return None
    return payload[offset]


_RPYT = struct.Struct("<fffH")


@dataclass(frozen=True, slots=True)
class RpytSetpoint:
    """The raw 3:0 commander packet: pitch as cflib sent it (negated), yaw rate as sent."""

    roll_deg: float
    pitch_deg: float
    yawrate_deg_s: float
    thrust: int


def parse_rpyt(payload: bytes) -> RpytSetpoint | None:
    """Decode ``<fffH`` (14 bytes; extra bytes ignored as the firmware does), or None."""
    if len(payload) < _RPYT.size:
        return None
    roll, pitch, yawrate, thrust = _RPYT.unpack_from(payload)
    return RpytSetpoint(roll, pitch, yawrate, thrust)


def build_rpyt(sp: RpytSetpoint) -> bytes:
    """Payload of a commander packet (the inverse of :func:`parse_rpyt`)."""
    return _RPYT.pack(sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)


def pack_timestamp24(time_ms: int) -> bytes:
    """The 24-bit little-endian millisecond timestamp of a log data packet (wraps)."""
    t = int(time_ms) & 0xFFFFFF
    return bytes((t & 0xFF, (t >> 8) & 0xFF, (t >> 16) & 0xFF))


DEFAULT_FIRMWARE_VERSION = "nanoflie-sim"  # as configured: a cf2 surface reports its own


@dataclass(frozen=True)
class ServiceConfig:
    protocol_version: int = 12
    firmware_version: str = DEFAULT_FIRMWARE_VERSION
    supervisor_bits: int = 0x0B  # can be armed, is armed, can fly (without a cf2 surface)
    radio_id: int = 0xE7  # last byte of the radio address: packed localization items
