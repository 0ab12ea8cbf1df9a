"""Contract: the session policy (docs/crtp.md, "Sessions") and the unserved-port warnings.

The client that linked last owns the vehicle. A second client's handshake takes over: the
first client's log blocks end, it is told on its console, and the takeover is counted and
logged. Commands from an address that does not own the session are refused, counted and
answered; the refused client is told once; emergency stops are served from anyone.
"""

from __future__ import annotations

import logging
import socket
import struct
import time

import pytest

from nanoflie.crtp.bridge import FakeCf2, FakeFirmware
from nanoflie.crtp.packets import Packet, parse_packet
from nanoflie.crtp.peer import CrtpPeer
from nanoflie.crtp.service import CrtpService

pytestmark = pytest.mark.system

A, B = ("127.0.0.1", 40001), ("127.0.0.1", 40002)


def ask(svc: CrtpService, addr, port: int, ch: int, payload: bytes,
        now: float = 0.0) -> list[Packet]:
    return [parse_packet(d).packet for _, d in svc.handle(Packet(port, ch, payload), addr, now)]


def console_text(svc: CrtpService) -> dict:
    out: dict = {}
    for addr, datagram in svc.due_console_packets():
        out[addr] = out.get(addr, "") + parse_packet(datagram).packet.payload.decode()
    return out


@pytest.fixture
def service():
    fw = FakeFirmware.with_standard_names()
    fw.cf2 = FakeCf2()
    return fw, CrtpService(fw)


def test_linking_takes_nothing_and_a_log_reset_ends_only_the_resetters_blocks(service):
    fw, svc = service
    roll = svc.log_toc.index_of("stabilizer.roll")
    ask(svc, A, 15, 1, b"")
    assert ask(svc, A, 5, 1, bytes((6, 1, 7)) + struct.pack("<H", roll))[0].payload[2] == 0
    ask(svc, A, 5, 1, bytes((3, 1, 1)))
    ask(svc, A, 7, 0, b"\x0a" + struct.pack("<ffff", 0, 0, 0, 0.5))  # A commands: it owns
    ask(svc, B, 15, 1, b"")  # B links, as cflib does: a log reset, the same block id 1
    assert ask(svc, B, 5, 1, b"\x05")[0].payload == bytes((5, 0, 0))
    assert ask(svc, B, 5, 1, bytes((6, 1, 7)) + struct.pack("<H", roll))[0].payload[2] == 0
    assert svc.session.owner == A and svc.session.takeovers == 0
    owners = sorted(b.owner for b in svc.logs.all_blocks())
    assert owners == [A, B]  # one table per client: A's block 1 is still there
    (addr, _), = svc.due_log_packets(0.02)
    assert addr == A
    assert B not in console_text(svc)


def test_commands_from_a_non_owner_are_refused_counted_and_answered(service):
    fw, svc = service
    cf2 = fw.cf2
    ask(svc, B, 15, 1, b"")
    ask(svc, B, 3, 0, struct.pack("<fffH", 0, 0, 0, 20000))  # B commands first: it owns
    ask(svc, A, 15, 1, b"")
    console_text(svc)
    fw.setpoints.clear()
    kp = svc.param_toc.index_of("pid_rate.roll_kp")
    fw.param_values["pid_rate.roll_kp"] = 250.0
    assert ask(svc, A, 3, 0, struct.pack("<fffH", 0, 0, 0, 40000)) == []
    assert ask(svc, A, 7, 0, b"\x0a" + struct.pack("<ffff", 0, 0, 0, 0.5)) == []
    assert ask(svc, A, 6, 0, struct.pack("<fff", 1, 2, 3)) == []
    (hl,) = ask(svc, A, 8, 0, struct.pack("<BBff?f", 7, 0, 0.5, 0.0, True, 2.0))
    assert hl.payload[3] == 16  # EBUSY
    (w,) = ask(svc, A, 2, 2, struct.pack("<Hf", kp, 1.0))
    assert w.payload == struct.pack("<Hf", kp, 250.0)  # the value that stands
    (log,) = ask(svc, A, 5, 1, bytes((6, 2, 7, 0, 0)))
    assert log.payload == bytes((6, 2, 0))  # log blocks are a reader's: served
    (mem,) = ask(svc, A, 4, 2, struct.pack("<BI", 0, 0) + b"xy")
    assert mem.payload[5] == 5  # EIO
    (arm,) = ask(svc, A, 9, 1, b"\x01\x01")
    assert arm.payload[:2] == bytes((0x81, 0))
    assert not fw.setpoints and not fw.setter_calls and not cf2.calls
    refused = svc.session.refused
    assert refused == {"setpoint": 2, "localization": 1, "high_level": 1, "param_write": 1,
                       "mem_write": 1, "arming": 1}
    assert svc.errors["not_owner"] == 7
    assert "refused" in console_text(svc)[A]  # told once ...
    ask(svc, A, 3, 0, struct.pack("<fffH", 0, 0, 0, 40000))
    assert console_text(svc) == {}  # ... not per packet
    # queries are answered for everyone; emergency stops are served from anyone
    assert ask(svc, A, 2, 1, struct.pack("<H", kp))[0].payload[3:] == struct.pack("<f", 250.0)
    ask(svc, A, 9, 1, b"\x03")
    ask(svc, A, 6, 1, b"\x03")
    assert cf2.named("emergency_stop") == [(), ()]
    # the owner commands as before
    ask(svc, B, 7, 0, b"\x0a" + struct.pack("<ffff", 0, 0, 0, 0.5))
    assert len(cf2.named("set_setpoint")) == 1
    assert svc.session.owner == B and svc.session.takeovers == 0


def test_the_first_commander_owns_until_it_stops_commanding(service):
    fw, svc = service
    ask(svc, A, 3, 0, struct.pack("<fffH", 0, 0, 0, 1), now=0.0)
    ask(svc, B, 3, 0, struct.pack("<fffH", 0, 0, 0, 2), now=0.1)  # A is active: refused
    ask(svc, A, 15, 0, b"ping", now=1.9)  # A's link is alive, but it stopped commanding
    assert [sp.thrust for sp in fw.setpoints] == [1] and svc.session.refused == {"setpoint": 1}
    console_text(svc)
    ask(svc, B, 3, 0, struct.pack("<fffH", 0, 0, 0, 3), now=2.2)  # 2.2 s idle: a takeover
    assert [sp.thrust for sp in fw.setpoints] == [1, 3]
    assert svc.session.owner == B and svc.session.takeovers == 1
    assert "now commands this Crazyflie" in console_text(svc)[A]


def test_a_stop_gives_the_vehicle_up(service):
    fw, svc = service
    ask(svc, A, 7, 0, b"\x0a" + struct.pack("<ffff", 0, 0, 0, 0.5), now=0.0)
    ask(svc, A, 3, 0, struct.pack("<fffH", 0, 0, 0, 0), now=0.1)  # close_link's goodbye
    ask(svc, A, 15, 0, b"ping", now=0.2)
    ask(svc, B, 7, 0, b"\x0a" + struct.pack("<ffff", 0, 0, 0, 0.7), now=0.3)
    assert svc.session.owner == B and svc.session.refused == {}
    assert "had stopped it" in console_text(svc)[A]


def test_a_closed_link_gives_the_vehicle_up_at_once(service):
    fw, svc = service
    ask(svc, A, 3, 0, struct.pack("<fffH", 0, 0, 0, 1), now=0.0)
    # A's link went silent (no ping for 0.6 s): a reconnect from a new socket takes over
    ask(svc, B, 3, 0, struct.pack("<fffH", 0, 0, 0, 2), now=0.6)
    assert [sp.thrust for sp in fw.setpoints] == [1, 2] and svc.session.owner == B


def test_unserved_ports_warn_once_each(caplog):
    fw = FakeFirmware.with_standard_names()  # the thesis-era firmware: no port 6 or 8
    with caplog.at_level(logging.WARNING, "nanoflie.crtp.peer"), \
            CrtpPeer(fw, port=0) as peer, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for datagram in [b"\x1c\x01", b"\x1c\x02", b"\xec", b"\x8c\x07", b"\x8c\x03", b"\xfc"]:
            sock.sendto(datagram, ("127.0.0.1", peer.port))
        sock.settimeout(2.0)
        sock.recv(64)  # the echo: everything before it was handled
        stats = peer.stats()
    lines = [r.getMessage() for r in caplog.records if "is not served" in r.getMessage()]
    assert len(lines) == 3, lines  # port 1, port 14, port 8: one line each
    assert any("port 8 (setpoint_hl)" in line for line in lines)
    assert stats.ignored == {"port_1_0": 2, "port_14_0": 1, "setpoint_hl_0": 2}


def test_cflib_passive_second_client_leaves_the_first_in_command(tmp_path, caplog):
    """Issue 28, item 3: B only connects and reads params; A keeps its log stream and its
    setpoints. B's own setpoint is refused and B is told; once A closes its link B may fly."""
    cflib_crtp = pytest.importorskip("cflib.crtp")
    import threading

    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from hil_common import within

    cflib_crtp.init_drivers()
    fw = FakeFirmware.with_standard_names()
    fw.cf2 = FakeCf2()
    second_text: list[str] = []
    samples: list[float] = []
    streaming = threading.Event()
    with caplog.at_level(logging.WARNING, "nanoflie.crtp.peer"), \
            CrtpPeer(fw, port=0) as peer:
        cf1 = Crazyflie(rw_cache=str(tmp_path))
        scf1 = SyncCrazyflie(peer.uri, cf=cf1)
        within(3.0, scf1.open_link)
        within(3.0, scf1.wait_for_params)
        conf = LogConfig("first", 20)
        conf.add_variable("stabilizer.roll")
        conf.data_received_cb.add_callback(lambda ts, data, c: samples.append(time.monotonic()))
        within(2.0, cf1.log.add_config, conf)
        within(2.0, conf.start)

        def stream() -> None:
            while not streaming.wait(0.05):
                cf1.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.4)

        feeder = threading.Thread(target=stream, daemon=True)
        feeder.start()
        time.sleep(0.3)
        assert samples, "the first client's log did not start"
        cf2 = Crazyflie(rw_cache=str(tmp_path))
        cf2.console.receivedChar.add_callback(second_text.append)
        scf2 = SyncCrazyflie(peer.uri, cf=cf2)
        within(3.0, scf2.open_link)
        within(3.0, scf2.wait_for_params)
        t_linked = time.monotonic()
        cf2.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.5)
        time.sleep(0.4)
        during = peer.stats()
        streaming.set()
        feeder.join(1.0)
        within(5.0, scf1.close_link)
        time.sleep(0.7)  # A's link is silent now
        cf2.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.6)
        time.sleep(0.3)
        after = peer.stats()
        within(5.0, scf2.close_link)
    assert [t for t in samples if t > t_linked + 0.2], "the first client's stream stopped"
    assert during.takeovers == 0 and during.refused.get("setpoint", 0) >= 1
    assert "refused" in "".join(second_text)
    heights = [sp.position.z for (sp,) in fw.cf2.named("set_setpoint")]
    assert pytest.approx(0.4) in heights and 0.5 not in heights and pytest.approx(0.6) in heights
    assert after.takeovers == 1
