"""Flood soak of ``serve``'s CRTP peer: its memory stays flat and it answers after the flood.

A real :class:`~nanoflie.serve.server.SimServer` (scenario ``hover_mocap``, real-time stepping, the
default link model) runs in a child process so that its RSS is measured alone. The parent
sends 100,000 TOC-info requests (``5c 03``) as fast as loopback takes them, then a full-size
echo flood (``fc`` plus 29 bytes) for ``seconds``, sampling the child's RSS every
``sample_s``. After the flood it times an echo round trip and a cflib connection up to
``wait_for_params()``. Loopback only; every phase is bounded in count and time.

Run: ``python benchmarks/bench_crtp_flood.py [SECONDS] [--out FILE.json]`` (default 60 s).
Acceptance (issue "Hardening"): RSS growth under 20 MB; cflib ready within 2 s after.
Not part of the unit suite; tests/crtp/test_crtp_flood.py is the bounded short version.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

SERVER = r"""
import json, sys, threading
from nanoflie.scenario import load_scenario
from nanoflie.serve.server import SimServer
srv = SimServer(load_scenario("hover_mocap"), port=0).start()
stop = threading.Event()
threading.Thread(target=srv.run, args=(stop,), daemon=True).start()
print(srv.peer.port, flush=True)
for line in sys.stdin:
    s = srv.peer.stats()
    l = s.link
    print(json.dumps({"packets_in": s.packets_in, "packets_out": s.packets_out,
                "replies_dropped": l.replies_dropped, "log_dropped": l.log_dropped,
                "max_queued": l.max_queued, "queued": l.queued,
                "max_queue_delay_s": l.max_queue_delay_s}), flush=True)
stop.set()
srv.close()
"""

TOC_INFO = b"\x5c\x03"
ECHO = b"\xfc" + bytes(range(29))
N_TOC = 100_000


def _send(sock: socket.socket, port: int, data: bytes) -> bool:
    try:
        sock.sendto(data, ("127.0.0.1", port))
        return True
    except OSError:  # a full send buffer
        time.sleep(0.0002)
        return False


def _drain(sock: socket.socket, stop: threading.Event) -> None:
    sock.settimeout(0.05)
    while not stop.is_set():
        try:
            sock.recv(64)
        except (TimeoutError, OSError):
            pass


def _rss_mb(proc: psutil.Process) -> float:
    return proc.memory_info().rss / 2**20


def _flood(port: int, proc: psutil.Process, seconds: float, sample_s: float) -> dict:
    samples: list[tuple[float, float]] = []
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stop = threading.Event()
    drain = threading.Thread(target=_drain, args=(sock, stop), daemon=True)
    drain.start()
    t0 = time.monotonic()
    next_sample = t0
    toc_sent = echo_sent = 0
    while toc_sent < N_TOC and time.monotonic() - t0 < 30.0:
        toc_sent += _send(sock, port, TOC_INFO)
    toc_s = time.monotonic() - t0
    t1 = time.monotonic()
    while (now := time.monotonic()) - t1 < seconds:
        if now >= next_sample:
            samples.append((round(now - t0, 2), round(_rss_mb(proc), 2)))
            next_sample += sample_s
        for _ in range(64):
            echo_sent += _send(sock, port, ECHO)
    samples.append((round(time.monotonic() - t0, 2), round(_rss_mb(proc), 2)))
    stop.set()
    drain.join(1.0)
    sock.close()
    return {
        "toc_sent": toc_sent,
        "toc_s": toc_s,
        "echo_sent": echo_sent,
        "echo_rate_pps": echo_sent / seconds,
        "rss_samples_mb": samples,
    }


def _echo_rtt(port: int, timeout_s: float = 2.0) -> float | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.02)
        tag = b"\xfcsoak-over"
        t0 = next_ping = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if time.monotonic() >= next_ping:
                sock.sendto(tag, ("127.0.0.1", port))
                next_ping += 0.2
            try:
                if sock.recv(64) == tag:
                    return time.monotonic() - t0
            except TimeoutError:
                pass
    return None


def _cflib_ready_s(port: int, timeout_s: float = 10.0) -> float | None:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    box: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        scf = SyncCrazyflie(f"udp://127.0.0.1:{port}", cf=Crazyflie(rw_cache=cache))

        def connect() -> None:
            t0 = time.monotonic()
            scf.open_link()
            scf.wait_for_params()
            box["s"] = time.monotonic() - t0
            scf.close_link()

        thread = threading.Thread(target=connect, daemon=True)
        thread.start()
        thread.join(timeout_s)
    return box.get("s")


def bench_crtp_flood(seconds: float = 60.0, sample_s: float = 1.0) -> dict:
    child = subprocess.Popen(
        [sys.executable, "-c", SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdin is not None
        port = int(child.stdout.readline())
        proc = psutil.Process(child.pid)
        time.sleep(1.0)  # let the server settle before the first sample
        rss0 = _rss_mb(proc)
        out = {"seconds": seconds, "port": port, "rss_start_mb": rss0}
        out.update(_flood(port, proc, seconds, sample_s))
        out["rss_end_mb"] = _rss_mb(proc)
        out["rss_growth_mb"] = out["rss_end_mb"] - rss0
        out["echo_after_flood_s"] = _echo_rtt(port)
        out["cflib_ready_after_flood_s"] = _cflib_ready_s(port)
        child.stdin.write("stats\n")
        child.stdin.flush()
        out["peer"] = json.loads(child.stdout.readline())
        out["pass"] = (
            out["rss_growth_mb"] < 20.0
            and out["cflib_ready_after_flood_s"] is not None
            and out["cflib_ready_after_flood_s"] < 2.0
        )
        return out
    finally:
        if child.stdin is not None:
            child.stdin.close()
        try:
            child.wait(5.0)
        except subprocess.TimeoutExpired:
            child.kill()


if __name__ == "__main__":
    secs = float(sys.argv[1]) if len(sys.argv) > 1 and not sys.argv[1].startswith("-") else 60.0
    result = bench_crtp_flood(secs)
    text = json.dumps(result, indent=1)
    if "--out" in sys.argv:
        Path(sys.argv[sys.argv.index("--out") + 1]).write_text(text + "\n")
    print(text)
