"""Contract: a param write of NaN, inf or a value out of range is refused, and the value
stays (issue "Hardening" 5).

On the write channel (2:2) the refusal is a reply carrying the value that stands: cflib
decodes every 2:2 reply as a value, so it learns the truth and its param queue moves on
(the firmware's short ``[id, errno]`` reply would stall that queue). Set-by-name (2:3) has
a status byte and gets EINVAL (NaN/inf) or ERANGE (out of range). The cflib part runs the
unmodified client against a real :class:`SimServer`, whose bridge carries the ranges.
"""

from __future__ import annotations

import math
import struct
import time

import pytest
from hil_common import within  # noqa: E402

from nanoflie.crtp.bridge import FakeFirmware
from nanoflie.crtp.packets import build_packet, parse_packet
from nanoflie.crtp.params import ERANGE
from nanoflie.crtp.service import CrtpService
from nanoflie.serve.sim_bridge import GAIN_RANGE

pytestmark = pytest.mark.system

ADDR = ("127.0.0.1", 1)
EINVAL = 22
REFUSED = [math.nan, math.inf, -math.inf, 1e38, -1.0]


def ask(svc: CrtpService, channel: int, payload: bytes) -> bytes:
    (reply,) = svc.handle(parse_packet(build_packet(2, channel, payload)).packet, ADDR, 0.0)
    return parse_packet(reply[1]).packet.payload


@pytest.fixture
def service():
    fw = FakeFirmware.with_standard_names()
    fw.param_ranges = {"pid_rate.roll_kp": GAIN_RANGE, "flightmode.stabModeYaw": (0, 1)}
    fw.param_values["pid_rate.roll_kp"] = 250.0
    return fw, CrtpService(fw)


@pytest.mark.parametrize("value", REFUSED)
def test_write_channel_refuses_with_the_value_that_stands(service, value):
    fw, svc = service
    kp = svc.param_toc.index_of("pid_rate.roll_kp")
    reply = ask(svc, 2, struct.pack("<Hf", kp, value))
    assert reply == struct.pack("<Hf", kp, 250.0)  # not an echo of the request
    assert fw.param_values["pid_rate.roll_kp"] == 250.0 and not fw.setter_calls
    assert svc.errors["param_rejected"] == 1
    assert ask(svc, 1, struct.pack("<H", kp)) == struct.pack("<HBf", kp, 0, 250.0)


def test_write_inside_the_range_is_applied_and_echoed(service):
    fw, svc = service
    kp = svc.param_toc.index_of("pid_rate.roll_kp")
    write = struct.pack("<Hf", kp, 1e4)
    assert ask(svc, 2, write) == write and fw.param_values["pid_rate.roll_kp"] == 1e4
    mode = svc.param_toc.index_of("flightmode.stabModeYaw")
    assert ask(svc, 2, struct.pack("<HB", mode, 2)) == struct.pack("<HB", mode, 0)
    assert fw.param_values["flightmode.stabModeYaw"] == 0.0 and svc.errors["param_rejected"] == 1


@pytest.mark.parametrize(("value", "err"), [(math.nan, EINVAL), (math.inf, EINVAL), (1e38, ERANGE)])
def test_set_by_name_refuses_with_an_error_code(service, value, err):
    fw, svc = service
    head = b"\x00pid_rate\x00roll_kp\x00"
    reply = ask(svc, 3, head + b"\x06" + struct.pack("<f", value))
    assert reply == head + bytes((err,))
    assert fw.param_values["pid_rate.roll_kp"] == 250.0
    assert ask(svc, 3, head + b"\x06" + struct.pack("<f", 2.0)) == head + b"\x00"


# -- the unmodified cflib against a real SimServer -----------------------------------------


def wait_for(pred, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_cflib_write_of_nan_inf_and_1e38_leaves_the_gain(tmp_path):
    cflib_crtp = pytest.importorskip("cflib.crtp")
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    from nanoflie.scenario import load_scenario
    from nanoflie.serve.server import SimServer

    if not cflib_crtp.CLASSES:
        cflib_crtp.init_drivers()
    with SimServer(load_scenario("hover_mocap"), port=0) as srv:
        ctl = srv.vehicle.controller
        kp0 = ctl.profile.rate_roll.kp
        scf = SyncCrazyflie(srv.uri, cf=Crazyflie(rw_cache=str(tmp_path)))
        within(2.0, scf.open_link)
        try:
            within(2.0, scf.wait_for_params)
            param = scf.cf.param
            standing = str(struct.unpack("<f", struct.pack("<f", kp0))[0])
            for value in (math.nan, math.inf, 1e38):
                within(2.0, param.set_value, "pid_rate.roll_kp", value)
                assert wait_for(lambda: param.get_value("pid_rate.roll_kp") == standing, 1.0)
                assert ctl.profile.rate_roll.kp == kp0
            within(2.0, param.set_value, "flightmode.stabModeYaw", 9)
            # the param queue was not stalled: a valid write goes through
            within(2.0, param.set_value, "pid_rate.roll_kp", 91.5)
            assert wait_for(lambda: param.get_value("pid_rate.roll_kp") == "91.5", 1.0)
            assert ctl.profile.rate_roll.kp == 91.5
            assert srv.bridge.stored["flightmode.stabModeYaw"] == 0.0
            assert srv.peer.stats().errors["param_rejected"] == 4
        finally:
            within(3.0, scf.close_link)
