"""Contract: 100,000 random and malformed packets do not crash the peer, leak memory, or
stop cflib from connecting afterwards.

The peer runs in a child process so its memory (RSS) is measured alone. The fuzzer sends
in batches, each closed by a LINKCTRL echo carrying a sequence number: when the echo
comes back the peer has handled the whole batch, so no datagram is lost to a full
socket buffer and every one of the 100,000 is really processed.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.system

psutil = pytest.importorskip("psutil")

cflib_crtp = pytest.importorskip("cflib.crtp")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402

cflib_crtp.init_drivers()

SERVER = r"""
import json, sys
from nanoflie.crtp.bridge import FakeFirmware
from nanoflie.crtp.peer import CrtpPeer, PeerOptions
from nanoflie.crtp.throttle import LinkOptions
fw = FakeFirmware.with_standard_names(read_only=frozenset({"stabilizer.controller"}))
peer = CrtpPeer(fw, port=0, options=PeerOptions(link=LinkOptions(mode="off"))).start()
print(peer.port, flush=True)
for line in sys.stdin:
    s = peer.stats()
    print(json.dumps({"packets_in": s.packets_in, "errors": s.errors,
                      "setpoints": len(fw.setpoints)}), flush=True)
peer.stop()
"""

N_PACKETS = 100_000
BATCH = 64  # well inside a default 208 kB socket buffer (~270 small datagrams)
ECHO = bytes((0xFC,))  # 15:0 with cflib's legacy bits


def _valid_commands(rng: np.random.Generator) -> list[bytes]:
    u16 = lambda v: struct.pack("<H", v)  # noqa: E731
    big = int(rng.choice([0, 1, 19, 20, 255, 256, 0x7FFF, 0xFFFE, 0xFFFF]))
    entries = b"".join(bytes((int(rng.integers(0, 256)),)) + u16(int(rng.integers(0, 40)))
                       for _ in range(9))
    return [
        b"\xfd\x00",  # link query (resets the connection)
        b"\xdd\x00", b"\xdd\x01", b"\xdd\x09",
        b"\x5d\x05", b"\x5c\x03", b"\x5c\x02" + u16(big), b"\x5c\x00" + bytes((big & 0xFF,)),
        b"\x5d\x06" + bytes((int(rng.integers(0, 256)),)) + entries,
        b"\x5d\x07" + bytes((int(rng.integers(0, 256)),)) + entries,
        b"\x5d\x03" + bytes((int(rng.integers(0, 20)), int(rng.integers(0, 256)))),
        b"\x5d\x08" + bytes((int(rng.integers(0, 20)),)) + u16(big),
        b"\x5d\x04\x01", b"\x5d\x02\x01",
        b"\x2c\x03", b"\x2c\x02" + u16(big), b"\x2d" + u16(big),
        b"\x2e" + u16(big) + struct.pack("<f", float(rng.normal())),
        b"\x2f\x00pid_rate\x00roll_kp\x00\x06" + struct.pack("<f", 1.0),
        b"\x2f\x08" + u16(big), b"\x2f\x07" + u16(big), b"\x2f\x04" + u16(big),
        b"\x4c\x01", b"\x4c\x02" + bytes((big & 0xFF,)), b"\x4d" + bytes(5), b"\x4e" + bytes(7),
        b"\x3c" + struct.pack("<fffH", *rng.normal(size=3), int(rng.integers(0, 65536))),
        b"\x7c" + bytes((int(rng.integers(0, 16)),)) + rng.bytes(int(rng.integers(0, 29))),
        b"\x9c\x0c", b"\x9d\x01\x01", b"\xff",
    ]


def fuzz_packets(rng: np.random.Generator, n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        kind = rng.random()
        if kind < 0.35:  # anything, including empty and oversize datagrams
            out.append(rng.bytes(int(rng.integers(0, 41))))
        elif kind < 0.6:  # a plausible header with a random payload
            header = (int(rng.integers(0, 16)) << 4) | 0x0C | int(rng.integers(0, 4))
            out.append(bytes((header,)) + rng.bytes(int(rng.integers(0, 31))))
        else:  # a valid command, whole or truncated, or with garbage appended
            cmds = _valid_commands(rng)
            cmd = cmds[int(rng.integers(0, len(cmds)))]
            cut = rng.random()
            if cut < 0.4:
                cmd = cmd[: int(rng.integers(0, len(cmd) + 1))]
            elif cut < 0.5:
                cmd = (cmd + rng.bytes(30))[:31]
            out.append(cmd)
    return out


def _drain_until_echo(sock: socket.socket, tag: bytes, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    received = 0
    while time.monotonic() < deadline:
        try:
            data = sock.recv(2048)
        except TimeoutError:
            continue
        received += 1
        if data == ECHO + tag:
            return received
    raise AssertionError(f"the peer did not answer echo {tag.hex()} within {timeout_s} s")


def within(timeout_s: float, fn, *args):
    """Run a cflib call in a thread; fail instead of hanging if it does not return."""
    box: dict = {}
    thread = threading.Thread(target=lambda: box.setdefault("v", fn(*args)), daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        pytest.fail(f"{fn.__name__} did not return within {timeout_s} s")
    return box.get("v")


@pytest.fixture
def server():
    proc = subprocess.Popen(
        [sys.executable, "-c", SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        port = int(proc.stdout.readline())
        yield proc, port
    finally:
        proc.stdin.close()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()


def _stats(proc) -> dict:
    proc.stdin.write("stats\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def _fuzz(sock, port, packets) -> None:
    for start in range(0, len(packets), BATCH):
        for datagram in packets[start : start + BATCH]:
            sock.sendto(datagram, ("127.0.0.1", port))
        tag = b"\xee" + struct.pack("<I", start)
        sock.sendto(ECHO + tag, ("127.0.0.1", port))
        _drain_until_echo(sock, tag, 5.0)


def test_fuzz_then_cflib_connects(server, tmp_path, record_property):
    proc, port = server
    rng = np.random.default_rng(20240613)
    packets = fuzz_packets(rng, N_PACKETS)
    rss = psutil.Process(proc.pid).memory_info
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.2)
        _fuzz(sock, port, fuzz_packets(rng, 10_000))  # warm-up: caches, counters, pools
        rss0 = rss().rss
        t0 = time.monotonic()
        _fuzz(sock, port, packets)
        fuzz_s = time.monotonic() - t0
        growth = rss().rss - rss0
        stats = _stats(proc)
        record_property("fuzz_s", fuzz_s)
        record_property("rss_growth_B", growth)
        record_property("errors", stats["errors"])
        assert proc.poll() is None, "the peer process died"
        assert stats["packets_in"] >= N_PACKETS + 10_000  # every datagram was handled
        assert stats["errors"].get("handler_exception", 0) == 0
        assert stats["errors"].get("loop_exception", 0) == 0
        assert stats["errors"]["truncated"] > 1000 and stats["errors"]["oversize"] > 1000
        assert fuzz_s < 15.0
        assert growth < 5 * 2**20, f"peer RSS grew by {growth / 2**20:.1f} MiB"

        sock.sendto(b"\xfd\x00", ("127.0.0.1", port))
        deadline = time.monotonic() + 2.0
        while True:  # skip log data from blocks the fuzzer started
            data = sock.recv(2048)
            if data[0] & 0xF3 == 0xF1:
                break
            assert time.monotonic() < deadline
        assert data[1:].startswith(b"Bitcraze Crazyflie")

    scf = SyncCrazyflie(f"udp://127.0.0.1:{port}", cf=Crazyflie(rw_cache=str(tmp_path)))
    t0 = time.monotonic()
    within(2.0, scf.open_link)
    within(2.0, scf.wait_for_params)
    record_property("connect_after_fuzz_s", time.monotonic() - t0)
    toc = scf.cf.param.toc.toc
    assert sum(len(names) for names in toc.values()) == 23 and len(toc["pid_rate"]) == 9
    assert np.isfinite(float(scf.cf.param.get_value("pid_attitude.roll_kp")))  # fuzzed value
    within(5.0, scf.close_link)
