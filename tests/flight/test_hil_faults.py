"""Contract: link faults in the loop with a served Crazyflie (``nanoflie fly --vehicle``).

A :class:`SimServer` (what ``nanoflie serve`` runs) steps hover_mocap in a thread of the test
process on the standard ports (CRTP p, mocap p + 100, truth p + 200).
- A client killed mid-flight (SIGKILL, no goodbye) leaves the served vehicle to the firmware's
  watchdog: level at 0.5 s, motors off at 2 s after the last setpoint.
- No peer, or no pose stream: :func:`~nanoflie.flight.hil.fly_vehicle` says which, promptly.
- The peer going away mid-flight ends the flight with a LinkError instead of a hang.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

pytest.importorskip("cflib.crtp")

from hil_common import (  # noqa: E402
    SHORT_HOVER,
    client_env,
    free_port_triple,
)

from nanoflie.core.errors import LinkError  # noqa: E402
from nanoflie.flight.hil import HilOptions, fly_vehicle  # noqa: E402
from nanoflie.hardware.crazyflie import CflibOptions  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402
from nanoflie.wire.side_streams import PORT_OFFSETS  # noqa: E402

pytestmark = pytest.mark.system


def test_killed_client_leaves_the_vehicle_to_the_watchdog(server, home, tmp_path, record_property):
    srv = server
    cmd = [
        sys.executable,
        "-m",
        "nanoflie.commands.cli",
        "fly",
        "hover_mocap",
        "--vehicle",
        srv.uri,
        "--out",
        str(tmp_path / "run"),
        "--no-figures",
        "--quiet",
    ]
    client = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=client_env(home)
    )
    try:
        v, bridge = srv.vehicle, srv.bridge
        t0 = time.monotonic()
        while time.monotonic() - t0 < 25.0 and float(v.truth().p_BinW[2]) < 0.3:
            assert client.poll() is None, client.stderr.read()
            time.sleep(0.01)
        assert float(v.truth().p_BinW[2]) >= 0.3, "the HIL client did not take off"
        client.kill()  # SIGKILL: no goodbye setpoint
        client.wait(5.0)
        t_last = bridge.last_setpoint_time
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0 and v.commander.watchdog_state != "levelled":
            time.sleep(0.002)
        t_level = time.monotonic() - t_last
        assert v.commander.watchdog_state == "levelled" and min(v.pwm) > 0
        while time.monotonic() - t0 < 2.5 and v.commander.watchdog_state != "shutdown":
            time.sleep(0.002)
        t_off = time.monotonic() - t_last
        record_property("watchdog_level_s", t_level)
        record_property("watchdog_off_s", t_off)
        assert v.commander.watchdog_state == "shutdown"
        assert 0.48 <= t_level <= 0.65
        assert 1.98 <= t_off <= 2.15
        time.sleep(0.02)
        assert max(v.pwm) == 0
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(5.0)


def test_missing_peer_or_pose_stream_is_a_clear_link_error(server, home, tmp_path):
    sc = load_scenario("hover_mocap", SHORT_HOVER)
    cache = CflibOptions(cache_dir=str(tmp_path / "toc"))
    port = free_port_triple()  # nobody listens there
    with pytest.raises(LinkError, match="cannot connect"):
        fly_vehicle(sc, f"udp://127.0.0.1:{port}", options=HilOptions(cflib=cache))
    mocap_port = port + PORT_OFFSETS["mocap"]
    quiet = HilOptions(cflib=cache, mocap_port=mocap_port, first_pose_timeout_s=0.3)
    with pytest.raises(LinkError, match=f"no pose stream at udp 127.0.0.1:{mocap_port}"):
        fly_vehicle(sc, server.uri, options=quiet)


def test_server_loss_mid_flight_raises_link_error(server, tmp_path):
    sc = load_scenario("hover_mocap", SHORT_HOVER)
    opts = HilOptions(cflib=CflibOptions(cache_dir=str(tmp_path / "toc")))
    kill_at: list[float] = []

    def progress(t: float, total: float) -> None:
        if t >= 1.0 and not kill_at:
            server.stop_event.set()  # the peer goes away without a word
            server.close()
            kill_at.append(time.monotonic())

    with pytest.raises(LinkError, match="lost|stalled"):
        fly_vehicle(sc, server.uri, seed=0, progress=progress, options=opts)
    assert kill_at, "the flight ended before the server was killed"
    assert time.monotonic() - kill_at[0] < 3.0  # reported, not hung
