"""Contract: the current firmware's CRTP surface, decoded as the firmware decodes it.

Every packet type of ports 0, 2 (persistent params), 4, 6, 7, 8 and 9 goes through a
:class:`CrtpService` over a :class:`FakeFirmware` whose :class:`FakeCf2` records the calls;
the expected values are worked out from the firmware's C (``crtp_commander_generic.c``,
``crtp_commander_high_level.c``, ``crtp_localization_service.c``, ``crtp_mem.c``,
``crtp_supervisor.c``, ``param_logic.c``, ``console.c``). The last test runs the unmodified
cflib against a :class:`CrtpPeer` and checks that what its API sends arrives decoded.
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest

from nanoflie.crtp.bridge import FakeCf2, FakeFirmware
from nanoflie.crtp.generic import quat_decompress
from nanoflie.crtp.packets import Packet, parse_packet
from nanoflie.crtp.service import CrtpService
from nanoflie.firmware.cf2.types import StabMode

pytestmark = pytest.mark.system

ADDR = ("127.0.0.1", 40001)
ABS, VEL, OFF = StabMode.ABS, StabMode.VELOCITY, StabMode.DISABLE


def make(**cf2) -> tuple[FakeFirmware, FakeCf2, CrtpService]:
    fw = FakeFirmware.with_standard_names()
    fw.param_values.update({"hlCommander.groupmask": 0.0, "pm.lowVoltage": 3.2})
    fw.param_types.update({"hlCommander.groupmask": "uint8_t"})
    fw.persistent = frozenset({"pm.lowVoltage"})
    fw.cf2 = FakeCf2(**cf2)
    return fw, fw.cf2, CrtpService(fw)


def ask(svc: CrtpService, port: int, ch: int, payload: bytes, addr=ADDR) -> list[Packet]:
    return [parse_packet(d).packet for _, d in svc.handle(Packet(port, ch, payload), addr, 0.0)]


def last_setpoint(cf2: FakeCf2):
    (sp,) = cf2.named("set_setpoint")[-1]
    return sp


def modes(sp) -> tuple:
    m = sp.mode
    return (m.x, m.y, m.z, m.roll, m.pitch, m.yaw, m.quat)


# -- generic setpoints (port 7) ----------------------------------------------------------------


def test_stop_is_a_cleared_setpoint():
    _, cf2, svc = make()
    ask(svc, 7, 0, b"\x00")
    sp = last_setpoint(cf2)
    assert modes(sp) == (OFF,) * 7 and sp.thrust == 0.0
    q = sp.attitude_quaternion
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0)  # memset, not the identity


@pytest.mark.parametrize(("kind", "yaw_sign"), [(8, 1.0), (1, -1.0)])
def test_velocity_world(kind, yaw_sign):
    _, cf2, svc = make()
    ask(svc, 7, 0, bytes((kind,)) + struct.pack("<ffff", 0.5, -0.25, 0.125, 30.0))
    sp = last_setpoint(cf2)
    assert modes(sp) == (VEL, VEL, VEL, OFF, OFF, VEL, OFF)
    assert sp.velocity.as_tuple() == (0.5, -0.25, 0.125)
    assert sp.attitude_rate.yaw == yaw_sign * 30.0


@pytest.mark.parametrize(("kind", "yaw_sign"), [(9, 1.0), (2, -1.0)])
def test_zdistance(kind, yaw_sign):
    _, cf2, svc = make()
    ask(svc, 7, 0, bytes((kind,)) + struct.pack("<ffff", 2.0, -3.0, 10.0, 0.75))
    sp = last_setpoint(cf2)
    assert modes(sp) == (OFF, OFF, ABS, ABS, ABS, VEL, OFF)
    assert (sp.attitude.roll, sp.attitude.pitch, sp.position.z) == (2.0, -3.0, 0.75)
    assert sp.attitude_rate.yaw == yaw_sign * 10.0


@pytest.mark.parametrize(("kind", "yaw_sign"), [(10, 1.0), (5, -1.0)])
def test_hover_is_body_frame_velocity_at_a_height(kind, yaw_sign):
    _, cf2, svc = make()
    ask(svc, 7, 0, bytes((kind,)) + struct.pack("<ffff", 0.25, -0.5, 45.0, 0.4))
    sp = last_setpoint(cf2)
    assert modes(sp) == (VEL, VEL, ABS, OFF, OFF, VEL, OFF) and sp.velocity_body
    assert (sp.velocity.x, sp.velocity.y) == (0.25, -0.5)
    assert sp.position.z == pytest.approx(0.4) and sp.attitude_rate.yaw == yaw_sign * 45.0


def test_position_and_altitude_hold():
    _, cf2, svc = make()
    ask(svc, 7, 0, b"\x07" + struct.pack("<ffff", 1.0, 2.0, 0.5, 90.0))
    sp = last_setpoint(cf2)
    assert modes(sp) == (ABS, ABS, ABS, OFF, OFF, ABS, OFF)
    assert sp.position.as_tuple() == (1.0, 2.0, 0.5) and sp.attitude.yaw == 90.0
    ask(svc, 7, 0, b"\x04" + struct.pack("<ffff", 1.0, 2.0, 5.0, -0.5))
    sp = last_setpoint(cf2)
    assert modes(sp) == (OFF, OFF, VEL, ABS, ABS, VEL, OFF) and sp.velocity.z == -0.5


def test_full_state_in_float32_with_the_compressed_quaternion():
    _, cf2, svc = make()
    q = (0.0, 0.0, math.sin(0.25), math.cos(0.25))  # x, y, z, w: yaw 0.5 rad
    comp = _quatcompress(q)
    data = struct.pack("<hhhhhhhhhIhhh", 1234, -500, 800, 100, -200, 300, 10, 20, -9810, comp,
                       1000, -2000, 3141)
    ask(svc, 7, 0, b"\x06" + data)
    sp = last_setpoint(cf2)
    assert modes(sp) == (ABS, ABS, ABS, OFF, OFF, OFF, ABS)
    assert sp.position.x == float(np.float32(1234) / np.float32(1000))
    assert sp.acceleration.z == float(np.float32(-9810) / np.float32(1000))
    k = np.float32(180.0) / (np.float32(np.pi) * np.float32(1000.0))
    assert sp.attitude_rate.yaw == float(k * np.float32(3141))
    got = sp.attitude_quaternion
    assert np.allclose((got.x, got.y, got.z, got.w), q, atol=2e-3)  # 9 bits per element
    assert quat_decompress(comp) == (got.x, got.y, got.z, got.w)


def _quatcompress(q) -> int:
    """``quatcompress`` (quatcompress.h), written out for the test."""
    i_largest = max(range(4), key=lambda i: abs(q[i]))
    negate = q[i_largest] < 0
    comp = i_largest
    for i in range(4):
        if i != i_largest:
            negbit = (q[i] < 0) ^ negate
            mag = int(511 * (abs(q[i]) / math.sqrt(0.5)) + 0.5)
            comp = (comp << 10) | (negbit << 9) | mag
    return comp


@pytest.mark.parametrize("rate", [0, 1])
def test_manual(rate):
    _, cf2, svc = make()
    ask(svc, 7, 0, b"\x0b" + struct.pack("<fffHB", 5.0, -6.0, 20.0, 30000, rate))
    sp = last_setpoint(cf2)
    rp = VEL if rate else ABS
    assert modes(sp) == (OFF, OFF, OFF, rp, rp, VEL, OFF) and sp.thrust == 30000.0
    got = (sp.attitude_rate.roll, sp.attitude_rate.pitch) if rate else (
        sp.attitude.roll, sp.attitude.pitch)
    assert got == (5.0, -6.0)


def test_cppm_emulation_scales_channels():
    _, cf2, svc = make()
    ask(svc, 7, 0, b"\x03" + bytes((0,)) + struct.pack("<HHHH", 2000, 1000, 1750, 1500))
    sp = last_setpoint(cf2)
    assert modes(sp) == (OFF, OFF, OFF, ABS, ABS, VEL, OFF)
    assert (sp.attitude.roll, sp.attitude.pitch) == (-50.0, 50.0)
    assert sp.attitude_rate.yaw == -200.0 and sp.thrust == pytest.approx(32767.5)


def test_bad_lengths_are_refused_and_unknown_types_stop():
    _, cf2, svc = make()
    ask(svc, 7, 0, b"\x0a" + bytes(15))  # hover needs 16 data bytes: the firmware asserts
    ask(svc, 7, 0, b"")
    assert cf2.named("set_setpoint") == [] and svc.errors["bad_setpoint"] == 2
    ask(svc, 7, 0, b"\x2a" + bytes(16))  # no decoder: the cleared setpoint goes on
    assert modes(last_setpoint(cf2)) == (OFF,) * 7 and svc.errors["unknown_setpoint_type"] == 1


def test_notify_setpoint_stop_meta_command():
    _, cf2, svc = make()
    ask(svc, 7, 1, struct.pack("<BI", 0, 250))
    ask(svc, 7, 1, struct.pack("<BH", 0, 250))
    assert cf2.named("notify_setpoints_stop") == [(250,)] and svc.errors["bad_setpoint"] == 1


# -- high-level commander (port 8) --------------------------------------------------------------


def test_high_level_commands_and_replies():
    fw, cf2, svc = make()
    (r,) = ask(svc, 8, 0, struct.pack("<BBff?f", 7, 0, 0.5, math.pi / 2, False, 2.0))
    assert r.payload == struct.pack("<BBff?f", 7, 0, 0.5, math.pi / 2, False, 2.0)[:3] + b"\0"
    assert cf2.named("hl_takeoff") == [(0.5, 2.0, pytest.approx(90.0))]
    ask(svc, 8, 0, struct.pack("<BBff?f", 8, 0, 0.0, 0.0, True, 3.0))
    assert cf2.named("hl_land") == [(0.0, 3.0, None)]  # use the current yaw
    ask(svc, 8, 0, struct.pack("<BBBBfffff", 12, 0, 1, 1, 1.0, -1.0, 0.5, -math.pi, 4.0))
    assert cf2.named("hl_go_to") == [
        (1.0, -1.0, 0.5, pytest.approx(-180.0), 4.0, True, True)]
    ask(svc, 8, 0, struct.pack("<BBBfffff", 4, 0, 0, 1.0, 2.0, 3.0, 0.0, 1.0))  # go to v1
    assert cf2.named("hl_go_to")[-1] == (1.0, 2.0, 3.0, 0.0, 1.0, False, False)
    ask(svc, 8, 0, struct.pack("<BBBBIB", 6, 3, 1, 0, 132, 5))
    assert cf2.named("hl_define_trajectory") == [(3, 0, 132, 5)]
    ask(svc, 8, 0, struct.pack("<BBBBBBf", 13, 0, 1, 0, 1, 3, 0.5))
    assert cf2.named("hl_start_trajectory") == [(3, 0.5, True, False, True)]
    ask(svc, 8, 0, struct.pack("<BB", 3, 0))
    assert cf2.named("hl_stop") == [()]
    cf2.hl_result = 16  # EBUSY from the stack goes back in byte 3
    (r,) = ask(svc, 8, 0, struct.pack("<BB", 3, 0))
    assert r.payload == bytes((3, 0, 0, 16))
    (r,) = ask(svc, 8, 0, b"\x63\x00\x00")
    assert r.payload == bytes((0x63, 0, 0, 8))  # ENOEXEC


def test_takeoff_and_land_with_velocity_reach_the_stack():
    fw, cf2, svc = make()
    (r,) = ask(svc, 8, 0, struct.pack("<BBf?f?f", 9, 0, 0.4, True, 0.0, True, 0.25))
    assert r.payload[3] == 0
    assert cf2.named("hl_takeoff_with_velocity") == [
        (pytest.approx(0.4), True, None, pytest.approx(0.25))]
    ask(svc, 8, 0, struct.pack("<BBf?f?f", 10, 0, 0.0, False, math.pi, False, 0.0))
    assert cf2.named("hl_land_with_velocity") == [(0.0, False, pytest.approx(180.0), 0.0)]
    # spiral (struct data_spiral: group mask, sideways, clockwise, phi, r0, rF, dz, duration)
    (r,) = ask(svc, 8, 0, struct.pack("<BBBBfffff", 11, 0, 1, 0, 1.5, 0.5, 0.25, -0.2, 3.0))
    assert r.payload == bytes((11, 0, 1, 0))
    assert cf2.named("hl_spiral") == [(1.5, 0.5, 0.25, pytest.approx(-0.2), 3.0, True, False)]
    cf2.hl_result = 16  # EBUSY from the stack goes back in byte 3
    (r,) = ask(svc, 8, 0, struct.pack("<BBBBfffff", 11, 0, 0, 1, 1.0, 0.5, 0.5, 0.0, 3.0))
    assert r.payload == bytes((11, 0, 0, 16))
    assert cf2.named("hl_spiral")[-1][5:] == (False, True)
    (r,) = ask(svc, 8, 0, struct.pack("<BBBBffff", 11, 0, 0, 0, 1.0, 0.5, 0.5, 0.0))
    assert r.payload[3] == 8 and len(cf2.named("hl_spiral")) == 2  # short: ENOEXEC, not run


def test_group_masks_follow_the_param():
    fw, cf2, svc = make()
    fw.param_values["hlCommander.groupmask"] = 0b0010
    ask(svc, 8, 0, struct.pack("<BB", 3, 0b0100))  # another group: answered 0, not run
    assert cf2.named("hl_stop") == []
    ask(svc, 8, 0, struct.pack("<BB", 3, 0b0110))
    ask(svc, 8, 0, struct.pack("<BB", 3, 0))  # 0: all groups
    assert len(cf2.named("hl_stop")) == 2
    ask(svc, 8, 0, struct.pack("<BB", 0, 0b1000))  # the deprecated set-group-mask command
    assert fw.param_values["hlCommander.groupmask"] == 8.0


# -- platform (port 13) -------------------------------------------------------------------------


def test_platform_version_commands_answer_as_the_current_firmware():
    from nanoflie.crtp.packets import ServiceConfig

    fw, cf2, svc = make()
    (r,) = ask(svc, 13, 1, b"\x00")
    assert r.payload == bytes((0, 12, 0, 0, 0))  # CRTP_PROTOCOL_VERSION as an int
    (r,) = ask(svc, 13, 1, b"\x01")
    assert r.payload == b"\x01" + cf2.release.encode()  # V_STAG, the surface's
    (r,) = ask(svc, 13, 1, b"\x02")
    assert r.payload == b"\x02Crazyflie 2.1"  # platformConfigGetDeviceTypeName
    cf2.device = "Crazyflie 2.1 with a very long device type name"
    (r,) = ask(svc, 13, 1, b"\x02")
    assert len(r.payload) == 30 and r.payload.startswith(b"\x02Crazyflie 2.1 with")
    svc = CrtpService(fw, ServiceConfig(firmware_version="lab build 7"))
    assert ask(svc, 13, 1, b"\x01")[0].payload == b"\x01lab build 7"  # configured: wins
    fw.cf2 = None  # the thesis-era firmware: the 2014 replies, no device type command
    svc = CrtpService(fw)
    assert ask(svc, 13, 1, b"\x00")[0].payload == bytes((0, 12))
    assert ask(svc, 13, 1, b"\x01")[0].payload == b"\x01nanoflie-sim"
    assert ask(svc, 13, 1, b"\x02") == [] and svc.errors["unknown_command"] == 1


# -- localization (port 6) ----------------------------------------------------------------------


def test_extpos_extpose_and_packed_items():
    _, cf2, svc = make()
    ask(svc, 6, 0, struct.pack("<fff", 1.0, 2.0, 3.0))
    ask(svc, 6, 1, b"\x08" + struct.pack("<7f", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0))
    items = struct.pack("<Bhhh", 0xE7, 1500, -250, 1000) + struct.pack("<Bhhh", 0x01, 9, 9, 9)
    ask(svc, 6, 2, items)
    assert cf2.named("extpos") == [(1.0, 2.0, 3.0), (1.5, -0.25, 1.0)]
    assert cf2.named("extpose") == [(1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)]
    assert svc.ports.loc.others == 1  # another Crazyflie's position
    ask(svc, 6, 1, b"\x09" + struct.pack("<BhhhI", 0xE7, 100, 200, 300, _quatcompress(
        (0.0, 0.0, 0.0, 1.0))))
    x, y, z, qx, qy, qz, qw = cf2.named("extpose")[-1]
    assert (x, y, z) == pytest.approx((0.1, 0.2, 0.3)) and (qx, qy, qz, qw) == (0, 0, 0, 1)


def test_localization_emergency_stops_and_deck_replies():
    _, cf2, svc = make()
    ask(svc, 6, 1, b"\x03")
    ask(svc, 6, 1, b"\x04")
    assert [c[0] for c in cf2.calls] == ["emergency_stop", "emergency_stop_watchdog"]
    assert ask(svc, 6, 1, b"\x02\x05hello")[0].payload == bytes((2, 5, 0))  # no Loco deck
    assert ask(svc, 6, 1, b"\x0b\x01\x00\x01\x00")[0].payload == bytes((11, 0))


# -- supervisor (port 9) ------------------------------------------------------------------------


def test_supervisor_info_arm_recover_and_stop():
    _, cf2, svc = make(info_bits=0x0009)
    assert ask(svc, 9, 0, b"\x0c")[0].payload == bytes((0x8C, 0x09, 0x00))
    assert ask(svc, 9, 0, b"\x04")[0].payload == bytes((0x84, 1))  # can fly: bit 3
    assert ask(svc, 9, 1, b"\x01\x01")[0].payload == bytes((0x81, 1, 1))
    assert cf2.named("arm") == [(True,)]
    assert ask(svc, 9, 1, b"\x02")[0].payload == bytes((0x82, 1, 1))
    assert ask(svc, 9, 1, b"\x03") == [] and cf2.named("emergency_stop") == [()]
    ask(svc, 9, 1, b"\x04")
    assert cf2.named("emergency_stop_watchdog") == [()]


# -- memory (port 4) ----------------------------------------------------------------------------


def test_memory_list_read_and_write():
    _, cf2, svc = make()
    assert ask(svc, 4, 0, b"\x01")[0].payload == bytes((1, 1))
    info = ask(svc, 4, 0, b"\x02\x00")[0].payload
    assert info == bytes((2, 0, 0x12)) + struct.pack("<I", 4096) + bytes(8)
    assert ask(svc, 4, 0, b"\x02\x01")[0].payload == bytes((2, 1))
    w = ask(svc, 4, 2, struct.pack("<BI", 0, 4090) + b"abcdef")[0].payload
    assert w == struct.pack("<BIB", 0, 4090, 0) and bytes(cf2.memory[4090:]) == b"abcdef"
    r = ask(svc, 4, 1, struct.pack("<BIB", 0, 4090, 6))[0].payload
    assert r == struct.pack("<BIB", 0, 4090, 0) + b"abcdef"
    assert ask(svc, 4, 1, struct.pack("<BIB", 0, 4095, 2))[0].payload[5] == 5  # EIO
    assert ask(svc, 4, 2, struct.pack("<BI", 0, 4095) + b"ab")[0].payload[5] == 5


# -- persistent params (port 2) and the console (port 0) ----------------------------------------


def test_persistent_params_store_get_state_and_clear():
    fw, _, svc = make()
    i = svc.param_toc.index_of("pm.lowVoltage")
    assert svc.param_toc.type_byte(i) == 0x06 | 0x10  # float, extended
    head = bytes((7,)) + struct.pack("<H", i)
    assert ask(svc, 2, 3, head)[0].payload == head + b"\x00\x01"  # extended type: persistent
    get = bytes((4,)) + struct.pack("<H", i)
    assert ask(svc, 2, 3, get)[0].payload == get + b"\x00" + struct.pack("<f", 3.2)
    fw.param_values["pm.lowVoltage"] = 3.4
    store = bytes((3,)) + struct.pack("<H", i)
    assert ask(svc, 2, 3, store)[0].payload == store + b"\x00"
    assert ask(svc, 2, 3, get)[0].payload == get + b"\x01" + struct.pack("<ff", 3.2, 3.4)
    clear = bytes((5,)) + struct.pack("<H", i)
    assert ask(svc, 2, 3, clear)[0].payload == clear + b"\x00"
    assert ask(svc, 2, 3, get)[0].payload[3] == 0
    kp = struct.pack("<H", svc.param_toc.index_of("pid_rate.roll_kp"))
    assert ask(svc, 2, 3, b"\x03" + kp)[0].payload == b"\x03" + kp + b"\x02"  # not persistent


def test_console_is_chunked_as_the_firmware_and_waits_for_a_client():
    _, cf2, svc = make()
    cf2.print("SYS: Crazyflie 2.1 is up and running!\nCPU: ")
    assert svc.due_console_packets() == []  # nobody linked: the packets wait
    ask(svc, 15, 1, b"")
    out = [parse_packet(d).packet for _, d in svc.due_console_packets()]
    assert [p.payload for p in out] == [b"SYS: Crazyflie 2.1 is up and r", b"unning!\n"]
    cf2.print("STM32F405\n")
    assert parse_packet(svc.due_console_packets()[0][1]).packet.payload == b"CPU: STM32F405\n"


def test_cflib_api_reaches_the_firmware(tmp_path):
    cflib_crtp = pytest.importorskip("cflib.crtp")
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.mem import MemoryElement, Poly4D
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from hil_common import within

    from nanoflie.crtp.peer import CrtpPeer

    cflib_crtp.init_drivers()
    fw, cf2, _ = make()
    cf2.print("SYS: banner\n")
    text: list[str] = []
    with CrtpPeer(fw, port=0) as peer:
        cf = Crazyflie(rw_cache=str(tmp_path))
        cf.console.receivedChar.add_callback(text.append)
        scf = SyncCrazyflie(peer.uri, cf=cf)
        within(3.0, scf.open_link)
        within(3.0, scf.wait_for_params)
        hl = cf.high_level_commander
        hl.takeoff(0.5, 2.0)
        cf.commander.send_hover_setpoint(0.1, 0.0, 0.0, 0.4)
        cf.extpos.send_extpos(1.0, 2.0, 3.0)
        cf.supervisor.send_emergency_stop()
        (mem,) = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        mem.trajectory = [Poly4D(1.5, Poly4D.Poly([0.25] * 8))]
        assert within(3.0, mem.write_data_sync)
        hl.define_trajectory(2, 0, 1)
        hl.start_trajectory(2, 1.0)
        deadline = time.monotonic() + 2.0
        hl.spiral(1.0, 0.3, 0.4, 0.2, 2.0, sideways=True)
        while not cf2.named("hl_spiral") and time.monotonic() < deadline:
            time.sleep(0.01)
        assert within(2.0, cf.supervisor.read_bitfield) == 0x0B
        within(5.0, scf.close_link)
        stats = peer.stats()
    assert "".join(text) == "SYS: banner\n"
    names = [c[0] for c in cf2.calls if c[0] != "trajectory_write"]
    assert names[:4] == ["hl_takeoff", "set_setpoint", "extpos", "emergency_stop"]
    assert cf2.named("hl_define_trajectory") == [(2, 0, 0, 1)]
    assert cf2.named("hl_start_trajectory") == [(2, 1.0, False, False, False)]
    assert cf2.named("hl_spiral") == [
        (1.0, pytest.approx(0.3), pytest.approx(0.4), pytest.approx(0.2), 2.0, True, False)]
    assert struct.unpack_from("<f", cf2.memory, 0)[0] == 0.25
    assert struct.unpack_from("<f", cf2.memory, 128)[0] == 1.5  # the piece's duration
    assert stats.errors == {}
