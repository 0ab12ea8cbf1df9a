"""Property-based fuzzing of the CRTP services (issue "Hardening": "the CRTP parser and
services"): :class:`CrtpService` over a :class:`FakeFirmware`, driven through every port and
channel with random payloads, valid commands, truncated ones and commands with garbage
appended, from several client addresses, as the peer dispatches them (parse, null probe,
handle, then the due log blocks).

Whatever arrives:

- no exception escapes the service (the peer would count it as ``handler_exception``);
- every reply is one well-formed CRTP datagram (a header and at most 30 payload bytes),
  addressed to a client that sent something, and one request gets at most a few replies;
- the state stays bounded: log blocks within the firmware's limits, the error and ignore
  counters keyed by kind (not by input), and every parameter finite and within its range
  (a NaN/inf or out-of-range write never takes, issue item 5);
- the echo comes back byte for byte.

The suite draws the same examples every run; ``NANOFLIE_FUZZ_EXAMPLES=N`` draws N new ones
(a hunt).
"""

from __future__ import annotations

import math
import os
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nanoflie.crtp.bridge import FakeFirmware, standard_param_names
from nanoflie.crtp.packets import MAX_PAYLOAD, Port, make_header, parse_packet
from nanoflie.crtp.service import CrtpService
from nanoflie.crtp.toc import LOG_MAX_BLOCKS, LOG_MAX_OPS

pytestmark = pytest.mark.system

EXAMPLES = int(os.environ.get("NANOFLIE_FUZZ_EXAMPLES", "40"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize="NANOFLIE_FUZZ_EXAMPLES" not in os.environ,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
CLIENTS = [("127.0.0.1", 40001), ("127.0.0.1", 40002), ("10.0.0.9", 5000)]
MAX_REPLIES = 4  # per request; today every request gets at most one
MAX_COUNTER_KINDS = 200  # distinct error/ignore kinds: bounded by the protocol, not the input
READ_ONLY = frozenset({"stabilizer.controller"})
RANGES = {"pid_rate.roll_kp": (0.0, 500.0), "flightmode.stabModeRoll": (0.0, 1.0)}
PARAM_NAMES = [n for n, _ in standard_param_names()]


class BrokenFirmware(FakeFirmware):
    """A bridge whose every call raises once ``broken`` is set (after the service is built):
    the bridge is foreign code to the service."""

    broken = False

    def _fail(self, what: str) -> None:
        if self.broken:
            raise RuntimeError(f"{what} failed")

    def _log_getter(self, name):
        sound = super()._log_getter(name)
        return lambda: self._fail(name) or sound()

    def _param_getter(self, name):
        sound = super()._param_getter(name)
        return lambda: (float("nan") if self.broken and name.endswith("kp")
                        else self._fail(name) or sound())

    def _param_setter(self, name):
        sound = super()._param_setter(name)
        return lambda value: self._fail(name) or sound(value)

    def on_setpoint(self, *args) -> None:
        self._fail("setpoint")
        super().on_setpoint(*args)

    def on_generic_setpoint(self, kind, payload) -> None:
        self._fail("generic setpoint")
        super().on_generic_setpoint(kind, payload)

    def time_ms(self) -> int:
        self._fail("clock")
        return super().time_ms()


def _firmware(broken: bool = False) -> FakeFirmware:
    cls = BrokenFirmware if broken else FakeFirmware
    fw = cls.with_standard_names(read_only=READ_ONLY)
    fw.param_ranges.update(RANGES)
    fw.clock = lambda: 0.0  # log stamps from the fuzzer's clock, not the host's
    return fw


PARAM_ID = CrtpService(_firmware()).param_toc.index_of  # name -> id, as the TOC has it
LOG_ID = CrtpService(_firmware()).log_toc.index_of


# -- packets ---------------------------------------------------------------------------------

U16 = st.one_of(st.integers(0, 40), st.sampled_from([255, 256, 0x7FFF, 0xFFFE, 0xFFFF]))
FLOAT_BYTES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(lambda v: struct.pack("<f", v)),
    st.sampled_from([1e38, -1e38, 3.4e38, 1.0, 0.5, 250.0, 600.0]).map(
        lambda v: struct.pack("<f", v)),
    st.binary(max_size=4),  # short, or a byte of a uint8 param
)


def _u16(v: int) -> bytes:
    return struct.pack("<H", v)


def _hdr(port: int, channel: int) -> bytes:
    return bytes((make_header(port, channel),))


@st.composite
def log_entries(draw, v2: bool) -> bytes:
    n = draw(st.integers(0, 10))
    out = b""
    for _ in range(n):
        kind = draw(st.integers(0, 255) | st.integers(1, 8))
        var = draw(U16)
        out += bytes((kind,)) + (_u16(var) if v2 else bytes((var & 0xFF,)))
    return out


@st.composite
def set_by_name(draw) -> bytes:
    group, _, name = draw(st.sampled_from(PARAM_NAMES + ["nope.nothing", "pid_rate."])).partition(
        ".")
    code = draw(st.sampled_from([0x06, 0x08, 0x00, 0x01, 0xFF]))
    return (_hdr(Port.PARAM, 3) + b"\x00" + group.encode() + b"\x00" + name.encode() + b"\x00"
            + bytes((code,)) + draw(FLOAT_BYTES))


@st.composite
def valid_command(draw) -> bytes:
    """A command each service knows, with plausible arguments."""
    block = draw(st.integers(0, 20) | st.integers(0, 255))
    options = [
        _hdr(Port.LINKCTRL, 0) + draw(st.binary(max_size=MAX_PAYLOAD)),
        _hdr(Port.LINKCTRL, 1), _hdr(Port.LINKCTRL, 2) + draw(st.binary(max_size=4)),
        _hdr(Port.PLATFORM, 1) + bytes((draw(st.integers(0, 3)),)),
        _hdr(Port.LOG, 0) + b"\x03", _hdr(Port.LOG, 0) + b"\x02" + _u16(draw(U16)),
        _hdr(Port.LOG, 0) + b"\x01", _hdr(Port.LOG, 0) + b"\x00" + bytes((draw(U16) & 0xFF,)),
        _hdr(Port.LOG, 1) + b"\x06" + bytes((block,)) + draw(log_entries(True)),
        _hdr(Port.LOG, 1) + b"\x07" + bytes((block,)) + draw(log_entries(True)),
        _hdr(Port.LOG, 1) + b"\x00" + bytes((block,)) + draw(log_entries(False)),
        _hdr(Port.LOG, 1) + b"\x01" + bytes((block,)) + draw(log_entries(False)),
        _hdr(Port.LOG, 1) + b"\x03" + bytes((block, draw(st.integers(0, 255)))),
        _hdr(Port.LOG, 1) + b"\x08" + bytes((block,)) + _u16(draw(U16)),
        _hdr(Port.LOG, 1) + bytes((draw(st.sampled_from([2, 4, 5, 9])), block)),
        _hdr(Port.PARAM, 0) + bytes((draw(st.integers(0, 3)),)) + _u16(draw(U16)),
        _hdr(Port.PARAM, 1) + _u16(draw(U16)),
        _hdr(Port.PARAM, 2) + _u16(draw(U16)) + draw(FLOAT_BYTES),
        _hdr(Port.PARAM, 2) + bytes((draw(U16) & 0xFF,)) + draw(FLOAT_BYTES),  # v1 ids
        draw(set_by_name()),
        _hdr(Port.PARAM, 3) + bytes((draw(st.integers(1, 9)),)) + _u16(draw(U16)),
        _hdr(Port.MEM, 0) + bytes((draw(st.integers(0, 3)), block)),
        _hdr(Port.MEM, draw(st.integers(1, 3))) + draw(st.binary(min_size=0, max_size=12)),
        _hdr(Port.COMMANDER, 0) + draw(st.binary(min_size=14, max_size=16)),
        _hdr(Port.COMMANDER_GENERIC, 0) + bytes((draw(st.integers(0, 20)),))
        + draw(st.binary(max_size=29)),
        _hdr(Port.SUPERVISOR, draw(st.integers(0, 1))) + bytes((draw(st.integers(0, 13)),))
        + draw(st.binary(max_size=2)),
    ]
    return draw(st.sampled_from(options))


@st.composite
def datagram(draw) -> bytes:
    kind = draw(st.integers(0, 9))
    if kind == 0:  # anything: empty, oversize, null headers
        return draw(st.binary(max_size=40))
    if kind <= 2:  # every port and channel, a random payload
        port, ch = draw(st.integers(0, 15)), draw(st.integers(0, 3))
        return bytes((draw(st.sampled_from([make_header(port, ch), (port << 4) | ch])),)) + draw(
            st.binary(max_size=MAX_PAYLOAD))
    cmd = draw(valid_command())
    cut = draw(st.integers(0, 9))
    if cut <= 2:  # truncated, down to the bare header
        return cmd[: draw(st.integers(1, len(cmd)))]
    if cut == 3:  # garbage appended, up to a full packet
        return (cmd + draw(st.binary(min_size=1, max_size=MAX_PAYLOAD)))[: MAX_PAYLOAD + 1]
    return cmd[: MAX_PAYLOAD + 1]


STEPS = st.lists(
    st.tuples(st.integers(0, len(CLIENTS) - 1), datagram(), st.floats(0.0, 0.2)),
    min_size=10,
    max_size=50,
)

# -- driving the service as the peer does ---------------------------------------------------


def _check_reply(reply, senders: set, where: str) -> None:
    addr, data = reply
    assert addr in senders, f"{where}: reply to {addr}, who sent nothing"
    assert isinstance(data, bytes) and 1 <= len(data) <= MAX_PAYLOAD + 1, (where, data)
    parsed = parse_packet(data)
    assert parsed.packet is not None, (where, data)


def _step(svc: CrtpService, addr, data: bytes, now: float) -> list:
    """One datagram through the peer's dispatch (peer.py ``_handle_datagram``)."""
    result = parse_packet(data)
    if result.packet is None:
        return []
    if result.is_null:
        return svc.handle_null(data, addr)
    return svc.handle(result.packet, addr, now)


def _drive(steps, broken: bool = False) -> tuple[CrtpService, FakeFirmware, int]:
    fw = _firmware(broken)
    svc = CrtpService(fw)
    fw.broken = broken
    now, senders, replies = 100.0, set(), 0
    for who, data, dt in steps:
        addr = CLIENTS[who]
        senders.add(addr)
        now += dt
        fw.clock = lambda t=now: t  # (not used by BrokenFirmware.time_ms)
        out = _step(svc, addr, data, now)
        assert len(out) <= MAX_REPLIES, (data.hex(), out)
        for r in out:
            _check_reply(r, senders, f"reply to {data.hex()}")
        if data[:1] in (b"\xfc", b"\xf0", b"\xf4", b"\xf8") and len(data) <= MAX_PAYLOAD + 1:
            assert out == [(addr, bytes((0xFC,)) + data[1:])], "the echo is byte for byte"
        for r in svc.due_log_packets(now):
            _check_reply(r, senders, "log data")
            assert r[1][0] >> 4 == Port.LOG and r[1][0] & 3 == 2
        replies += len(out)
    return svc, fw, replies


def _check_state(svc: CrtpService, fw: FakeFirmware) -> None:
    assert len(svc.logs.tables) <= svc.logs.max_clients
    for table in svc.logs.tables.values():  # the firmware's limits, per client
        assert len(table.blocks) <= LOG_MAX_BLOCKS
        assert table.ops_in_use() <= LOG_MAX_OPS
    assert len(svc.errors) + len(svc.ignored) <= MAX_COUNTER_KINDS
    for name, value in fw.param_values.items():
        assert math.isfinite(value), f"{name} took {value}"
        lo, hi = RANGES.get(name, (-math.inf, math.inf))
        assert lo <= value <= hi, f"{name} = {value} outside [{lo}, {hi}]"
    assert all(name not in READ_ONLY for name, _ in fw.setter_calls)


@FUZZ
@given(STEPS, st.booleans())
def test_any_packet_sequence_is_answered_within_bounds(steps, broken: bool) -> None:
    svc, fw, _ = _drive(steps, broken)
    _check_state(svc, fw)
    # the log blocks still running keep sending, each to its owner, for 10 simulated s
    now = 100.0 + sum(dt for _, _, dt in steps)
    senders = {CLIENTS[who] for who, _, _ in steps}
    for k in range(100):
        for r in svc.due_log_packets(now + 0.1 * k):
            _check_reply(r, senders, "log data after the fuzz")


@FUZZ
@given(st.integers(0, 15), st.integers(0, 3), st.binary(max_size=MAX_PAYLOAD))
def test_every_port_and_channel_with_any_payload(port: int, channel: int, payload: bytes) -> None:
    svc, fw, _ = _drive([(0, bytes((make_header(port, channel),)) + payload, 0.01)])
    _check_state(svc, fw)


def test_every_port_and_channel_empty_and_full() -> None:
    """Each of the 64 (port, channel) pairs with no payload and with 30 bytes of 0x00 / 0xff,
    after a connection with a running log block (the fixed cases a hunt starts from)."""
    connect = [
        (0, _hdr(Port.LINKCTRL, 1), 0.0),
        (0, _hdr(Port.LOG, 1) + b"\x06\x01" + b"\x07\x00\x00\x07\x01\x00", 0.0),  # 2 floats
        (0, _hdr(Port.LOG, 1) + b"\x08\x01" + _u16(10), 0.0),  # every 10 ms
    ]
    for port in range(16):
        for ch in range(4):
            for payload in (b"", bytes(MAX_PAYLOAD), b"\xff" * MAX_PAYLOAD):
                steps = [*connect, (1, bytes((make_header(port, ch),)) + payload, 0.05)]
                svc, fw, _ = _drive(steps)
                _check_state(svc, fw)


def _fixed_commands() -> list[bytes]:
    """One of each command the services know, with arguments on and past their edges."""
    kp, mode, ro = (PARAM_ID(n) for n in ("pid_rate.roll_kp", "flightmode.stabModeRoll",
                                           "stabilizer.controller"))
    n_params, vbat = len(PARAM_NAMES), LOG_ID("pm.vbat")
    f = lambda v: struct.pack("<f", v)  # noqa: E731
    by_name = lambda g, n, code, raw: (_hdr(Port.PARAM, 3) + b"\x00" + g + b"\x00" + n  # noqa: E731
                                       + b"\x00" + bytes((code,)) + raw)
    entries = b"".join(bytes((t,)) + _u16(v) for t, v in
                       [(7, 0), (1, vbat), (8, 1), (2, 2), (0x77, 3), (9, 4), (7, 0xFFFF)])
    return [
        _hdr(Port.LINKCTRL, 0) + b"echo", _hdr(Port.LINKCTRL, 1), _hdr(Port.LINKCTRL, 2) + b"x",
        _hdr(Port.PLATFORM, 1) + b"\x00", _hdr(Port.PLATFORM, 1) + b"\x01",
        _hdr(Port.PLATFORM, 1) + b"\x07", _hdr(Port.PLATFORM, 0) + b"\x00",
        *(_hdr(Port.LOG, 0) + bytes((c,)) + _u16(v) for c in (0, 1, 2, 3, 9) for v in (0, 99)),
        *(_hdr(Port.PARAM, 0) + bytes((c,)) + _u16(v) for c in (0, 1, 2, 3) for v in (kp, 999)),
        _hdr(Port.LOG, 1) + b"\x06\x05" + entries, _hdr(Port.LOG, 1) + b"\x07\x05" + entries,
        _hdr(Port.LOG, 1) + b"\x00\x06" + b"\x07\x00\x01\x01",
        _hdr(Port.LOG, 1) + b"\x01\x06" + b"\x07\x02",
        _hdr(Port.LOG, 1) + b"\x06\x01" + b"\x07\x00\x00",  # block 1 exists: EEXIST
        *(_hdr(Port.LOG, 1) + bytes((c, b)) + x for c in (3, 8) for b in (1, 5, 200)
          for x in (b"\x00", b"\x00\x00", b"\xff\xff")),
        *(_hdr(Port.LOG, 1) + bytes((c, b)) for c in (2, 4, 5, 9) for b in (1, 200)),
        *(_hdr(Port.PARAM, 1) + _u16(i) for i in (kp, mode, ro, n_params, 0xFFFF)),
        *(_hdr(Port.PARAM, 2) + _u16(i) + raw for i in (kp, ro, n_params)
          for raw in (f(math.nan), f(math.inf), f(1e38), f(100.0), b"\x01", b"")),
        *(_hdr(Port.PARAM, 2) + _u16(mode) + bytes((v,)) for v in (0, 1, 2, 255)),
        by_name(b"pid_rate", b"roll_kp", 0x06, f(math.nan)),
        by_name(b"pid_rate", b"roll_kp", 0x06, f(600.0)),
        by_name(b"pid_rate", b"roll_kp", 0x06, f(12.0)),
        by_name(b"pid_rate", b"roll_kp", 0x08, b"\x01"),
        by_name(b"stabilizer", b"controller", 0x08, b"\x01"),
        by_name(b"pid_rate", b"nope", 0x06, f(1.0)), by_name(b"\xff", b"\xfe", 0x06, b""),
        *(_hdr(Port.PARAM, 3) + bytes((c,)) + _u16(i) for c in range(1, 10)
          for i in (kp, n_params)),
        *(_hdr(Port.MEM, 0) + bytes((c, 0)) for c in (1, 2, 3)),
        *(_hdr(Port.MEM, ch) + bytes(8) for ch in (1, 2, 3)),
        _hdr(Port.COMMANDER, 0) + struct.pack("<fffH", 1.0, -2.0, 30.0, 40000),
        _hdr(Port.COMMANDER, 0) + struct.pack("<fffH", math.nan, math.inf, -math.inf, 65535),
        _hdr(Port.COMMANDER, 1) + bytes(14),
        *(_hdr(Port.COMMANDER_GENERIC, ch) + bytes((k,)) + bytes(range(28)) for ch in (0, 1)
          for k in (0, 1, 2, 3, 5, 7, 255)),
        *(_hdr(Port.SUPERVISOR, ch) + bytes((c, a)) for ch in (0, 1) for c in (0, 1, 2, 0x0C)
          for a in (0, 1)),
        *(_hdr(port, ch) + b"hello" for port in (Port.CONSOLE, Port.LOCALIZATION,
                                                 Port.SETPOINT_HL) for ch in range(4)),
        b"\xff", b"\xf3\x00", b"\xff\xff",
    ]


FIXED = _fixed_commands()


def test_each_command_whole_truncated_and_padded() -> None:
    """Every fixed command after a connection with a running log block: whole, cut at every
    length down to the bare header, and padded with 0x00 / 0xff to a full packet; each from
    the connected client and from a stranger, on a sound and on a broken bridge."""
    connect = [
        (0, _hdr(Port.LINKCTRL, 1), 0.0),
        (0, _hdr(Port.LOG, 1) + b"\x06\x01" + b"\x07\x00\x00\x07\x01\x00", 0.0),
        (0, _hdr(Port.LOG, 1) + b"\x08\x01" + _u16(10), 0.0),
    ]
    variants = 0
    for cmd in FIXED:
        cuts = [cmd[:n] for n in range(1, len(cmd) + 1)]
        pads = [(cmd + pad * MAX_PAYLOAD)[: MAX_PAYLOAD + 1] for pad in (b"\x00", b"\xff")]
        some = [cmd[:1], cmd[: max(1, len(cmd) // 2)], cmd, *pads]
        for data, who, broken in [(d, 0, False) for d in cuts + pads] + [
                (d, who, broken) for d in some for who, broken in ((2, False), (0, True))]:
            svc, fw, _ = _drive([*connect, (who, data, 0.05), (0, ECHO_TAG, 0.05)], broken)
            _check_state(svc, fw)
            variants += 1
    assert variants > 1500


ECHO_TAG = _hdr(Port.LINKCTRL, 0) + b"still here"


def test_the_fuzz_reaches_the_services() -> None:
    """A fixed script through the strategies' commands: the services answer (a fuzz whose
    packets all fell into one error path would prove nothing)."""
    script = [
        (0, _hdr(Port.LINKCTRL, 1), 0.0),
        (0, _hdr(Port.LINKCTRL, 0) + b"ping", 0.0),
        (0, _hdr(Port.PLATFORM, 1) + b"\x00", 0.0),
        (0, _hdr(Port.LOG, 0) + b"\x03", 0.0),
        (0, _hdr(Port.PARAM, 0) + b"\x03", 0.0),
        (0, _hdr(Port.PARAM, 1) + _u16(0), 0.0),
        (0, _hdr(Port.PARAM, 2) + _u16(PARAM_ID("pid_rate.roll_kp"))
         + struct.pack("<f", math.nan), 0.0),
        (0, _hdr(Port.PARAM, 2) + _u16(PARAM_ID("pid_rate.roll_kp"))
         + struct.pack("<f", 1e38), 0.0),
        (0, _hdr(Port.PARAM, 2) + _u16(PARAM_ID("pid_rate.roll_kp"))
         + struct.pack("<f", 250.0), 0.0),
        (0, _hdr(Port.LOG, 1) + b"\x06\x01" + b"\x07\x00\x00", 0.0),
        (0, _hdr(Port.LOG, 1) + b"\x08\x01" + _u16(10), 0.0),
        (0, _hdr(Port.SUPERVISOR, 0) + b"\x0c", 0.05),
    ]
    svc, fw, replies = _drive(script)
    _check_state(svc, fw)
    assert replies == len(script)  # each of these requests has one answer
    assert fw.param_values["pid_rate.roll_kp"] == 250.0
    assert svc.errors["param_rejected"] == 2 and svc.log_packets >= 1


def test_a_bridge_that_raises_while_the_service_is_built() -> None:
    """Found by this fuzz on the service of commit 1673d96: its constructor read the param
    defaults through ``_safe_get`` before ``errors`` existed, so a raising getter gave
    AttributeError. The errors are counted, and the service answers."""
    fw = _firmware(broken=True)
    fw.broken = True  # the getters raise from the start
    svc = CrtpService(fw)
    assert svc.errors["bridge_get"] > 0
    replies = _step(svc, CLIENTS[0], _hdr(Port.PARAM, 1) + _u16(0), 1.0)
    assert len(replies) == 1
    _check_reply(replies[0], {CLIENTS[0]}, "param read on a broken bridge")
