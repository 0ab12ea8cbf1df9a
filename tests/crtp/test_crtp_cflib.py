"""Contract: Bitcraze's unmodified cflib connects to the CRTP peer over udp://.

Every cflib call runs in a thread joined with a timeout, because cflib has no timeouts
over UDP: a peer that fails to answer must fail the test, not hang the suite.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.system

cflib_crtp = pytest.importorskip("cflib.crtp")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.log import LogConfig  # noqa: E402
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402
from cflib.crtp.udpdriver import UdpDriver  # noqa: E402
from hil_common import within  # noqa: E402

from nanoflie.crtp.bridge import FakeFirmware, RecordedSetpoint  # noqa: E402
from nanoflie.crtp.peer import CrtpPeer  # noqa: E402

cflib_crtp.init_drivers()


@pytest.fixture
def firmware() -> FakeFirmware:
    return FakeFirmware.with_standard_names(read_only=frozenset({"stabilizer.controller"}))


@pytest.fixture
def peer(firmware):
    with CrtpPeer(firmware, port=0) as p:
        yield p


def connect(uri: str, cache: Path) -> tuple[SyncCrazyflie, float]:
    scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=str(cache)))
    t0 = time.monotonic()
    within(2.0, scf.open_link)
    within(2.0, scf.wait_for_params)
    return scf, time.monotonic() - t0


def log_rate(scf: SyncCrazyflie, period_ms: int, duration_s: float) -> tuple[float, float, int]:
    """(host-clock rate, firmware-timestamp rate, samples) of a 4-variable log block."""
    samples: list[tuple[float, int]] = []
    conf = LogConfig("rate", period_ms)
    for name in ("stabilizer.roll", "stabilizer.pitch", "motor.m1", "pm.vbat"):
        conf.add_variable(name)
    conf.data_received_cb.add_callback(lambda ts, data, c: samples.append((time.monotonic(), ts)))
    within(2.0, scf.cf.log.add_config, conf)
    within(2.0, conf.start)
    time.sleep(duration_s)
    within(2.0, conf.stop)
    time.sleep(0.05)
    assert len(samples) > 10, "no log data arrived"
    (h0, f0), (h1, f1) = samples[0], samples[-1]
    n = len(samples) - 1
    return n / (h1 - h0), n / ((f1 - f0) / 1000.0), len(samples)


def test_connect_log_param_setpoint_and_reconnect(peer, firmware, tmp_path, record_property):
    firmware.log_values["stabilizer.roll"] = 12.5
    firmware.log_values["motor.m1"] = 41000
    firmware.param_values["pid_rate.roll_kp"] = 250.0
    scf, connect_s = connect(peer.uri, tmp_path)
    record_property("connect_s", connect_s)
    assert connect_s < 2.0
    cf = scf.cf
    assert cf.param.get_value("pid_rate.roll_kp") == "250.0"
    assert cf.log.toc.get_element_by_complete_name("motor.m1").ctype == "uint16_t"

    host_hz, fw_hz, n = log_rate(scf, 10, 3.0)
    record_property("log_rate_hz", host_hz)
    # The firmware's stamps give the rate the peer sent (a dropped packet lowers it); the host's
    # clock adds the scheduling of a shared 2-core machine, so it only has to be near it.
    assert fw_hz == pytest.approx(100.0, rel=0.05)
    assert host_hz == pytest.approx(100.0, rel=0.15)

    got: list[dict] = []
    conf = LogConfig("values", 100)
    conf.add_variable("stabilizer.roll")
    conf.add_variable("motor.m1")
    conf.data_received_cb.add_callback(lambda ts, data, c: got.append(data))
    within(2.0, cf.log.add_config, conf)
    within(2.0, conf.start)
    time.sleep(0.35)
    assert got and got[-1] == {"stabilizer.roll": 12.5, "motor.m1": 41000}

    within(2.0, cf.param.set_value, "pid_rate.roll_kp", 123.25)
    deadline = time.monotonic() + 2.0
    while cf.param.get_value("pid_rate.roll_kp") != "123.25" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert list(firmware.setter_calls) == [("pid_rate.roll_kp", 123.25)]
    assert cf.param.get_value("pid_rate.roll_kp") == "123.25"  # from the echo
    with pytest.raises(AttributeError, match="read-only"):
        cf.param.set_value("stabilizer.controller", 2)

    updates: list[tuple[str, str]] = []
    cf.param.add_update_callback(
        group="pid_rate", name="yaw_kd", cb=lambda n, v: updates.append((n, v))
    )
    firmware.param_values["pid_rate.yaw_kd"] = 0.5
    assert peer.notify_param("pid_rate.yaw_kd")
    deadline = time.monotonic() + 2.0
    while not updates and time.monotonic() < deadline:
        time.sleep(0.01)
    assert updates == [("pid_rate.yaw_kd", "0.5")]

    # cflib negates pitch on the wire; the bridge gets the raw wire values
    within(2.0, cf.commander.send_setpoint, 3.0, 4.0, -20.0, 35000)
    deadline = time.monotonic() + 2.0
    while RecordedSetpoint(3.0, -4.0, -20.0, 35000) not in firmware.setpoints:
        assert time.monotonic() < deadline, f"setpoint not forwarded: {firmware.setpoints}"
        time.sleep(0.01)

    within(5.0, scf.close_link)
    assert firmware.setpoints[-1] == RecordedSetpoint(0.0, -0.0, 0.0, 0)  # close_link's stop
    stats = peer.stats()
    assert stats.errors == {} and stats.connections == 1 and stats.log_blocks == 2

    # a second connection: TOCs come from the cache, and the peer starts afresh
    assert {p.name for p in tmp_path.glob("*.json")} == {
        f"{stats.log_toc_crc:08X}.json",
        f"{stats.param_toc_crc:08X}.json",
    }
    scf2, reconnect_s = connect(peer.uri, tmp_path)
    record_property("reconnect_s", reconnect_s)
    assert peer.stats().connections == 2
    # the closed client's blocks end once its link has been silent (its pings stopped)
    deadline = time.monotonic() + 15.0
    while peer.stats().log_blocks:
        assert time.monotonic() < deadline, "the closed client's log blocks never ended"
        time.sleep(0.1)
    host_hz, _, _ = log_rate(scf2, 20, 1.0)
    assert host_hz == pytest.approx(50.0, rel=0.1)
    within(5.0, scf2.close_link)


@pytest.mark.slow
def test_log_rate_10_s(peer, tmp_path, record_property):
    scf, _ = connect(peer.uri, tmp_path)
    host_hz, fw_hz, n = log_rate(scf, 10, 10.0)
    record_property("log_rate_10s_hz", host_hz)
    assert host_hz == pytest.approx(100.0, rel=0.05) and fw_hz == pytest.approx(100.0, rel=0.05)
    within(5.0, scf.close_link)


def _free_scan_port() -> int:
    for port in range(19850, 19860):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    pytest.skip("all of ports 19850-19859 are taken")


def test_scan_finds_the_peer(firmware):
    port = _free_scan_port()
    with CrtpPeer(firmware, port=port) as peer:
        found = within(3.0, UdpDriver().scan_interface)
        assert [f"udp://127.0.0.1:{port}", ""] in found
        assert peer.stats().connections == 0  # a probe is not a connection


def test_stop_is_prompt_and_frees_the_port(firmware):
    peer = CrtpPeer(firmware, port=0).start()
    port = peer.port
    t0 = time.monotonic()
    peer.stop()
    assert time.monotonic() - t0 < 0.5
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # the socket is closed


def test_throughput_cap_delays_past_capacity(firmware, tmp_path, record_property):
    """Ten 100 Hz blocks of 26 bytes (31 B packets) ask for 31 kB/s: the cap holds it to
    about 5,900 B/s and records the delay and the drops."""
    with CrtpPeer(firmware, port=0) as peer:
        scf, _ = connect(peer.uri, tmp_path)
        confs = []
        for i in range(10):
            conf = LogConfig(f"heavy{i}", 10)
            for name in (
                "stabilizer.roll",
                "stabilizer.pitch",
                "stabilizer.yaw",
                "gyro.x",
                "gyro.y",
                "gyro.z",
                "motor.m1",
            ):
                conf.add_variable(name)
            within(2.0, scf.cf.log.add_config, conf)
            within(2.0, conf.start)
            confs.append(conf)
        time.sleep(2.5)
        link = peer.stats().link
        within(5.0, scf.close_link)
    record_property("capped_rate_B_s", link.rate_B_s)
    record_property("max_queue_delay_s", link.max_queue_delay_s)
    record_property("dropped", link.packets_dropped)
    assert 5900 * 0.8 < link.rate_B_s < 5900 * 1.1
    assert link.packets_dropped > 0 and link.max_queue_delay_s > 0.1
