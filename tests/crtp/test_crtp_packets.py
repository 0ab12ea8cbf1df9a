"""Unit tests of the CRTP peer's pure parts: packets, TOCs, value packing, log blocks,
the link model and the protocol service (no sockets)."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.crtp import logblocks as lb
from nanoflie.crtp.bridge import (
    FakeFirmware,
    LogVariable,
    RecordedSetpoint,
    standard_log_names,
)
from nanoflie.crtp.packets import (
    MAX_PAYLOAD,
    Packet,
    ParseError,
    RpytSetpoint,
    build_packet,
    build_rpyt,
    make_header,
    pack_timestamp24,
    parse_packet,
    parse_rpyt,
    read_u16,
)
from nanoflie.crtp.service import CrtpService
from nanoflie.crtp.throttle import LinkOptions, LinkShaper
from nanoflie.crtp.toc import CTYPES, TocError, build_toc, pack_value, unpack_value

pytestmark = pytest.mark.unit

ADDR = ("127.0.0.1", 40000)

# -- packets ---------------------------------------------------------------------------


@given(st.binary(max_size=64))
def test_parse_never_raises_and_classifies(data):
    result = parse_packet(data)
    if not data:
        assert result.packet is None and result.error == ParseError.EMPTY
    elif len(data) > 31:
        assert result.packet is None and result.error == ParseError.OVERSIZE
    else:
        assert result.error is None
        assert result.packet.port == data[0] >> 4
        assert result.packet.channel == data[0] & 3
        assert result.packet.payload == data[1:]
        assert result.is_null == ((data[0] & 0xF3) == 0xF3)


@given(st.integers(0, 15), st.integers(0, 3), st.binary(max_size=MAX_PAYLOAD))
def test_build_parse_round_trip(port, channel, payload):
    datagram = build_packet(port, channel, payload)
    assert datagram[0] & 0x0C == 0x0C  # cflib's legacy bits are set
    assert parse_packet(datagram).packet == Packet(port, channel, payload)


def test_header_bits_known_answers():
    assert make_header(15, 1) == 0xFD  # LINKCTRL source, as cflib sends it
    assert make_header(5, 2) == 0x5E
    assert parse_packet(b"\xff").is_null
    assert parse_packet(b"\xf3").is_null  # bits 3:2 ignored
    with pytest.raises(ValueError, match="exceeds 30"):
        build_packet(2, 0, bytes(31))


@given(st.floats(-1e6, 1e6, width=32), st.floats(-1e6, 1e6, width=32),
       st.floats(-1e6, 1e6, width=32), st.integers(0, 0xFFFF))
def test_rpyt_round_trip(roll, pitch, yawrate, thrust):
    sp = RpytSetpoint(roll, pitch, yawrate, thrust)
    payload = build_rpyt(sp)
    assert payload == struct.pack("<fffH", roll, pitch, yawrate, thrust)
    assert parse_rpyt(payload) == sp
    assert parse_rpyt(payload[:13]) is None


def test_readers_and_timestamp():
    assert read_u16(b"\x34\x12", 0) == 0x1234
    assert read_u16(b"\x34", 0) is None
    assert pack_timestamp24(0x01ABCDEF) == b"\xef\xcd\xab"  # 24 bits, little-endian, wraps


# -- value packing ---------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in CTYPES if not CTYPES[n].is_float])
@given(value=st.floats(allow_nan=True, allow_infinity=True))
def test_int_packing_saturates_and_truncates(name, value):
    ct = CTYPES[name]
    got = unpack_value(ct, pack_value(ct, value))
    assert ct.lo <= got <= ct.hi
    if math.isnan(value):
        assert got == 0
    elif ct.lo < value < ct.hi:
        assert got == math.trunc(value)
    else:
        assert got == (ct.hi if value > 0 else ct.lo)


@given(st.floats(width=32, allow_nan=False))
def test_float_packing_exact_for_float32(value):
    assert unpack_value(CTYPES["float"], pack_value(CTYPES["float"], value)) == value


def test_float_overflow_becomes_inf_not_an_exception():
    assert unpack_value(CTYPES["float"], pack_value(CTYPES["float"], 1e39)) == math.inf
    assert unpack_value(CTYPES["FP16"], pack_value(CTYPES["FP16"], -1e5)) == -math.inf
    assert unpack_value(CTYPES["uint16_t"], b"\x01") is None


def test_type_codes_match_cflib():
    from cflib.crazyflie.log import LogTocElement
    from cflib.crazyflie.param import ParamTocElement

    for ct in CTYPES.values():
        assert LogTocElement.types[ct.log_code][0] == ct.name
        assert LogTocElement.types[ct.log_code][2] == ct.size
        assert ParamTocElement.types[ct.param_code][0] == ct.name


# -- TOC ---------------------------------------------------------------------------------

SPEC = [("stabilizer.roll", "float", False), ("pm.state", "int8_t", False)]


def _expected_crc(seed: bytes, items):
    crc = zlib.crc32(seed)
    for type_byte, group, name in items:
        crc = zlib.crc32(struct.pack("<IB", crc, type_byte) + group + b"\0" + name)
    return crc


def test_toc_crc_known_answer_and_stable():
    log = build_toc("log", SPEC)
    items = [(7, b"stabilizer", b"roll"), (4, b"pm", b"state")]
    want = _expected_crc(b"nanoflie/crtp/log-toc", items)
    assert log.crc == want
    assert build_toc("log", SPEC).crc == log.crc  # stable across builds


def test_toc_crc_differs_between_log_and_param_and_on_any_change():
    base = build_toc("log", SPEC).crc
    assert build_toc("param", SPEC).crc != base
    assert build_toc("log", []).crc != build_toc("param", []).crc
    assert build_toc("log", SPEC[::-1]).crc != base
    assert build_toc("log", [SPEC[0], ("pm.state", "uint8_t", False)]).crc != base
    assert build_toc("log", [SPEC[0], ("pm.statf", "int8_t", False)]).crc != base
    ro = build_toc("param", [("a.b", "float", True)]).crc
    assert ro != build_toc("param", [("a.b", "float", False)]).crc


def test_toc_items_v2_format():
    toc = build_toc("param", [("pid_rate.roll_kp", "float", False), ("x.y", "uint8_t", True)])
    assert toc.info_v2() == b"\x03" + struct.pack("<HI", 2, toc.crc)
    assert build_toc("log", SPEC).info_v2()[-2:] == bytes((16, 128))
    assert toc.item_v2(0) == b"\x02\x00\x00\x06pid_rate\0roll_kp\0"
    assert toc.item_v2(1) == b"\x02\x01\x00\x48x\0y\0"  # 0x08 u8 | 0x40 read-only
    assert toc.item_v2(2) == b"\x02"


@pytest.mark.parametrize(
    "name", ["nodot", "a.b.c", ".x", "x.", "g" * 12 + "." + "n" * 13, "grü.n"]
)
def test_toc_rejects_bad_names(name):
    with pytest.raises(TocError):
        build_toc("log", [(name, "float", False)])


def test_toc_name_length_limit_is_inclusive():
    build_toc("log", [("g" * 12 + "." + "n" * 12, "float", False)])  # 12 + 12 + 2 = 26
    with pytest.raises(TocError, match="duplicate"):
        build_toc("log", [SPEC[0], SPEC[0]])
    with pytest.raises(TocError, match="unknown C type"):
        build_toc("log", [("a.b", "double", False)])


def test_standard_names_fit_the_toc():
    assert len(build_toc("log", [(n, t, False) for n, t in standard_log_names()])) == 20


# -- log blocks ------------------------------------------------------------------------


def _blocks():
    toc = build_toc("log", [(f"g.v{i}", "float", False) for i in range(10)])
    return lb.LogBlocks(toc)


def test_log_block_error_codes():
    b = _blocks()
    assert b.create(1, [(7, 0)], ADDR) == lb.OK
    assert b.create(1, [(7, 0)], ADDR) == lb.EEXIST
    assert b.create(2, [(7, 99)], ADDR) == lb.ENOENT and 2 not in b.blocks  # rolled back
    assert b.create(3, [(7, i % 10) for i in range(7)], ADDR) == lb.E2BIG  # 28 > 26 bytes
    assert b.append(1, [(7, 1)] * 5) == lb.OK  # 6 floats = 24 bytes
    assert b.append(1, [(7, 2)]) == lb.E2BIG and b.blocks[1].payload_len() == 24
    assert b.append(1, [(1, 2), (1, 3)]) == lb.OK  # two u8 fit the last 2 bytes
    assert b.append(9, [(7, 0)]) == lb.ENOENT
    assert b.start(9, 100, 0.0) == lb.ENOENT and b.stop(9) == lb.ENOENT
    assert b.delete(1) == lb.OK and b.delete(1) == lb.ENOENT
    for i in range(16):
        assert b.create(100 + i, [(7, 0)], ADDR) == lb.OK
    assert b.create(200, [(7, 0)], ADDR) == lb.ENOMEM


def test_log_block_op_limit():
    b = _blocks()
    for i in range(14):
        assert b.create(i, [(1, 0)] * 9, ADDR) == lb.OK  # 126 ops
    assert b.create(20, [(1, 0)] * 3, ADDR) == lb.ENOMEM


def test_log_schedule_absolute_grid_and_single_shot():
    rng = np.random.default_rng(7)
    b = _blocks()
    b.create(1, [(7, 0)], ADDR)
    b.start(1, 10, now=0.0)
    sent, now = 0, 0.0
    while now < 10.0:  # a loop that wakes 0-3 ms late every time: no drift
        now = b.next_due() + rng.uniform(0.0, 0.003)
        sent += len(b.pop_due(now))
    assert abs(sent - 1000) <= 1
    sent_after_stall = len(b.pop_due(now + 1.0))  # a 1 s stall skips ticks, no burst
    assert sent_after_stall == 1 and b.next_due() == pytest.approx(now + 1.01)
    b.create(2, [(7, 0)], ADDR)
    b.start(2, 0, now=20.0)
    assert [blk.block_id for blk in b.pop_due(20.0)].count(2) == 1
    assert all(blk.block_id != 2 for blk in b.pop_due(30.0))


def test_sample_block_converts_to_fetch_type():
    toc = build_toc("log", [("motor.m1", "uint16_t", False), ("s.r", "float", False)])
    b = lb.LogBlocks(toc)
    b.create(5, [(0x07, 0), (0x01, 1), (0x08, 1)], ADDR)  # u16 as float, float as u8 and FP16

    def boom():
        raise RuntimeError("sensor")

    payload, failures = lb.sample_block(b.blocks[5], [lambda: 70000.7, lambda: 2.75], 0x123456)
    assert payload[:4] == b"\x05\x56\x34\x12"
    assert struct.unpack("<fBe", payload[4:]) == (65535.0, 2, 2.75)
    assert failures == 0
    assert lb.sample_block(b.blocks[5], [boom, lambda: 1.0], 0)[1] == 1


# -- link model ------------------------------------------------------------------------


def test_token_bucket_delay_grows_past_capacity():
    shaper = LinkShaper(LinkOptions(capacity_B_s=1000.0, burst_B=100.0), now=0.0)
    for _ in range(10):  # 300 bytes at once: 100 in the burst, the rest queue at 1000 B/s
        assert shaper.submit(ADDR, bytes(30), 0.0)
    assert len(shaper.pop_ready(0.0)) == 3  # 90 bytes fit the burst
    assert shaper.next_ready() == pytest.approx(0.020)  # 120 bytes - 100 tokens = 20 ms
    assert len(shaper.pop_ready(0.2)) == 7
    assert shaper.stats().max_queue_delay_s == pytest.approx(0.2)
    assert shaper.stats().packets_delayed == 7


def test_token_bucket_drop_and_queue_limit():
    drop = LinkShaper(LinkOptions(mode="drop", capacity_B_s=1000.0, burst_B=60.0), now=0.0)
    assert [drop.submit(ADDR, bytes(30), 0.0) for _ in range(3)] == [True, True, False]
    assert drop.submit(ADDR, bytes(30), 0.03)  # 30 ms refill 30 bytes
    opts = LinkOptions(capacity_B_s=1000.0, burst_B=31.0, max_queue_delay_s=0.05)
    limited = LinkShaper(opts, 0.0)
    accepted = sum(limited.submit(ADDR, bytes(31), 0.0) for _ in range(10))
    assert accepted == 2 and limited.stats().packets_dropped == 8  # 2nd waits 31 ms, 3rd 62
    assert limited.submit(ADDR, bytes(31), 0.0, droppable=False)  # replies only wait
    assert limited.next_ready() == 0.0 and limited.stats().queued == 3
    assert limited._queue[-1][0] == pytest.approx(0.062)
    off = LinkShaper(LinkOptions(mode="off", capacity_B_s=100.0, burst_B=31.0), 0.0)
    assert all(off.submit(ADDR, bytes(31), 0.0) for _ in range(100))


# -- service (protocol, no sockets) ---------------------------------------------------------


def _service(**kw):
    fw = FakeFirmware.with_standard_names(**kw)
    return fw, CrtpService(fw)


def _ask(svc, port, ch, payload):
    replies = svc.handle(Packet(port, ch, bytes(payload)), ADDR, 0.0)
    return [parse_packet(d).packet for _, d in replies]


def test_connect_sequence_replies():
    fw, svc = _service()
    (r,) = _ask(svc, 15, 1, [0])
    assert r.payload.startswith(b"Bitcraze Crazyflie") and len(r.payload) == 30
    assert _ask(svc, 13, 1, [0])[0].payload == bytes((0, 12))
    assert _ask(svc, 5, 1, [5])[0].payload == bytes((5, 0, 0))
    info = _ask(svc, 5, 0, [3])[0].payload
    assert struct.unpack("<BHI", info[:7]) == (3, 20, svc.log_toc.crc)
    assert _ask(svc, 4, 0, [1])[0].payload == bytes((1, 0))
    (echo,) = _ask(svc, 15, 0, struct.pack("<Bd", 0, 1.5))
    assert echo.payload == struct.pack("<Bd", 0, 1.5)
    assert svc.handle_null(b"\xff", ADDR) == [(ADDR, b"\xff")]


def test_param_read_write_and_read_only():
    fw, svc = _service(read_only=frozenset({"stabilizer.controller"}))
    kp = svc.param_toc.index_of("pid_rate.roll_kp")
    ro = svc.param_toc.index_of("stabilizer.controller")
    fw.param_values["stabilizer.controller"] = 2
    write = struct.pack("<Hf", kp, 3.5)
    assert _ask(svc, 2, 2, write)[0].payload == write
    assert fw.param_values["pid_rate.roll_kp"] == 3.5
    assert _ask(svc, 2, 1, struct.pack("<H", kp))[0].payload == struct.pack("<HBf", kp, 0, 3.5)
    # a read-only write is answered with the value that stands, and counted
    assert _ask(svc, 2, 2, struct.pack("<HB", ro, 7))[0].payload == struct.pack("<HB", ro, 2)
    assert fw.param_values["stabilizer.controller"] == 2 and svc.errors["param_read_only"] == 1
    assert _ask(svc, 2, 1, struct.pack("<H", 999))[0].payload == struct.pack("<HB", 999, 2)
    update = svc.param_update_packet("pid_rate.roll_kp")
    assert update is None  # no client linked yet (the writer is a raw tool)
    _ask(svc, 15, 1, [0])
    addr, datagram = svc.param_update_packet("pid_rate.roll_kp")
    assert addr == ADDR and datagram[1:] == b"\x01" + struct.pack("<Hf", kp, 3.5)


def test_log_control_replies_and_stream():
    fw, svc = _service()
    roll = svc.log_toc.index_of("stabilizer.roll")
    fw.log_values["stabilizer.roll"] = -1.25
    create = bytes((6, 1, 0x77)) + struct.pack("<H", roll)
    assert _ask(svc, 5, 1, create)[0].payload == bytes((6, 1, 0))
    assert _ask(svc, 5, 1, create)[0].payload == bytes((6, 1, lb.EEXIST))
    assert _ask(svc, 5, 1, [3, 1, 1])[0].payload == bytes((3, 1, 0))
    assert _ask(svc, 5, 1, [3, 9, 1])[0].payload == bytes((3, 9, lb.ENOENT))
    assert _ask(svc, 5, 1, [42, 1])[0].payload == bytes((42, 1, lb.ENOEXEC))
    (addr, datagram), = svc.due_log_packets(0.0105)
    pk = parse_packet(datagram).packet
    assert (pk.port, pk.channel, pk.payload[0]) == (5, 2, 1)
    assert struct.unpack("<f", pk.payload[4:]) == (-1.25,)
    _ask(svc, 15, 1, [0])  # linking again keeps them: only a log reset drops them
    assert len(svc.logs.all_blocks()) == 1
    _ask(svc, 5, 1, [5])
    assert svc.logs.all_blocks() == []


def test_setpoints_are_forwarded_raw():
    fw, svc = _service()
    assert _ask(svc, 3, 0, struct.pack("<fffH", 1.0, -2.0, 3.0, 40000)) == []
    assert fw.setpoints[-1] == RecordedSetpoint(1.0, -2.0, 3.0, 40000)
    _ask(svc, 7, 0, b"\x07abc")
    assert fw.generic_setpoints[-1] == (7, b"abc")
    _ask(svc, 3, 0, b"\x00" * 5)
    assert svc.errors["truncated"] == 1


def test_non_finite_setpoints_are_refused_counted_and_told_once():
    """Issue 28: the thesis-era firmware too never sees a NaN or inf setpoint."""
    fw, svc = _service()
    _ask(svc, 15, 1, [0])
    for bad in (math.nan, math.inf, -math.inf):
        assert _ask(svc, 3, 0, struct.pack("<fffH", 0.0, bad, 0.0, 40000)) == []
    assert not fw.setpoints and svc.errors["nonfinite"] == 3
    _ask(svc, 3, 0, struct.pack("<fffH", 1e38, 0.0, 0.0, 40000))  # finite: the firmware's
    assert fw.setpoints[-1].roll_deg == pytest.approx(1e38)
    text = b"".join(parse_packet(d).packet.payload for _, d in svc.due_console_packets())
    assert text.count(b"refused a RPYT setpoint: pitch is nan") == 1


def test_bridge_exceptions_are_counted_not_raised():
    def bad():
        raise ValueError("broken sensor")

    class Broken(FakeFirmware):
        def log_variables(self):
            return [LogVariable("a.b", "float", bad)]

        def on_setpoint(self, *args):
            raise RuntimeError("commander")

    svc = CrtpService(Broken())
    _ask(svc, 3, 0, struct.pack("<fffH", 0, 0, 0, 0))
    _ask(svc, 5, 1, bytes((6, 1, 7, 0, 0)))
    _ask(svc, 5, 1, [3, 1, 1])
    assert len(svc.due_log_packets(1.0)) == 1
    assert svc.errors["bridge_setpoint"] == 1 and svc.errors["bridge_get"] == 1


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 15), st.integers(0, 3), st.binary(max_size=30))
def test_service_never_raises(port, channel, payload):
    _, svc = _service()
    for _, datagram in svc.handle(Packet(port, channel, payload), ADDR, 0.0):
        assert 1 <= len(datagram) <= 31
