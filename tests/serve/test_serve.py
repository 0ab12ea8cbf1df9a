"""Contract: ``nanoflie serve`` behaves like a Crazyflie for the unmodified cflib.

A simulated vehicle steps on the wall clock behind a CRTP peer; cflib connects over
``udp://``, writes a gain that lands in the live firmware, flies it up with raw setpoints,
and the firmware's watchdog levels and stops it when the client goes quiet. The hardware
adapter (:class:`CflibVehicle`) and the mocap stream reader run against the same server.
Every cflib call runs under a timeout: a hang fails the test instead of the suite.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest

pytestmark = pytest.mark.system

cflib_crtp = pytest.importorskip("cflib.crtp")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402
from hil_common import free_base_port, within  # noqa: E402

from nanoflie.core.constants import GRAVITY_M_S2  # noqa: E402
from nanoflie.core.errors import LinkError, ScenarioError  # noqa: E402
from nanoflie.core.messages import Attitude, Battery, ImuSample, Setpoint  # noqa: E402
from nanoflie.hardware.crazyflie import CflibOptions, CflibVehicle  # noqa: E402
from nanoflie.hardware.mocap import UdpMocapSource  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402
from nanoflie.serve.server import SimServer, main_serve, serve  # noqa: E402
from nanoflie.wire.side_streams import side_ports  # noqa: E402

if not cflib_crtp.CLASSES:
    cflib_crtp.init_drivers()

LIFT_THRUST = 60000  # the camera-carrying CF1 hovers near 90 % throttle (thesis fig. 7.2)


@pytest.fixture(scope="module")
def server():
    srv = SimServer(load_scenario("hover_mocap"), port=0).start()
    stop = threading.Event()
    thread = threading.Thread(target=srv.run, args=(stop,), daemon=True)
    thread.start()
    yield srv
    stop.set()
    thread.join(2.0)
    srv.close()
    assert not thread.is_alive()


def connect(uri: str, cache) -> tuple[SyncCrazyflie, float]:
    scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=str(cache)))
    t0 = time.monotonic()
    within(2.0, scf.open_link)
    within(2.0, scf.wait_for_params)
    return scf, time.monotonic() - t0


def wait_for(pred: Callable[[], bool], timeout_s: float, poll_s: float = 0.005) -> float | None:
    """Seconds until ``pred()`` holds, or None."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return time.monotonic() - t0
        time.sleep(poll_s)
    return None


def test_param_write_reaches_the_live_firmware(server, tmp_path, record_property):
    scf, t_connect = connect(server.uri, tmp_path)
    record_property("connect_s", t_connect)
    try:
        cf = scf.cf
        ctl = server.vehicle.controller
        kp0 = float(cf.param.get_value("pid_rate.roll_kp"))
        assert kp0 == pytest.approx(ctl.profile.rate_roll.kp)
        within(2.0, cf.param.set_value, "pid_rate.roll_kp", 91.5)
        assert wait_for(lambda: cf.param.get_value("pid_rate.roll_kp") == "91.5", 1.0) is not None
        assert ctl.profile.rate_roll.kp == 91.5
        within(2.0, cf.param.set_value, "flightmode.stabModeYaw", 1)
        assert wait_for(lambda: server.bridge.stored["flightmode.stabModeYaw"] == 1.0, 1.0)
    finally:
        within(3.0, scf.close_link)


def test_setpoints_lift_and_the_watchdog_stops_a_silent_client(server, tmp_path, record_property):
    v, bridge = server.vehicle, server.bridge
    scf, _ = connect(server.uri, tmp_path)
    cf = scf.cf
    z0 = float(v.truth().p_BinW[2])
    for _ in range(5):
        cf.commander.send_setpoint(0, 0, 0, 0)  # thrust-lock release
        time.sleep(0.01)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0 and float(v.truth().p_BinW[2]) < z0 + 0.10:
        cf.commander.send_setpoint(0, 0, 0, LIFT_THRUST)
        time.sleep(0.01)
    t_rise = time.monotonic() - t0
    record_property("rise_10cm_s", t_rise)
    assert float(v.truth().p_BinW[2]) > z0 + 0.10, "thrust setpoints did not lift the vehicle"
    # the client dies: no more setpoints, no goodbye (the link stays open)
    t_last = bridge.last_setpoint_time
    assert v.commander.watchdog_state == "active" and min(v.pwm) > 0
    levelled = wait_for(lambda: v.commander.watchdog_state == "levelled", 1.0)
    assert levelled is not None
    t_level = time.monotonic() - t_last
    assert min(v.pwm) > 0, "levelling must keep the motors running"
    off = wait_for(lambda: v.commander.watchdog_state == "shutdown", 2.5)
    assert off is not None
    t_off = time.monotonic() - t_last
    assert wait_for(lambda: max(v.pwm) == 0, 0.05) is not None
    record_property("watchdog_level_s", t_level)
    record_property("watchdog_off_s", t_off)
    assert 0.48 <= t_level <= 0.65
    assert 1.98 <= t_off <= 2.15
    within(3.0, scf.close_link)


def test_close_link_goodbye_cuts_thrust_then_watchdog(server, tmp_path):
    v, bridge = server.vehicle, server.bridge
    scf, _ = connect(server.uri, tmp_path)
    cf = scf.cf
    for thrust in (0, 0, 30000, 30000, 30000):
        cf.commander.send_setpoint(0, 0, 0, thrust)
        time.sleep(0.02)
    assert wait_for(lambda: min(v.pwm) > 0, 0.5) is not None
    within(3.0, scf.close_link)  # sends one (0, 0, 0, 0) setpoint and nothing else
    assert wait_for(lambda: max(v.pwm) == 0, 0.1) is not None
    t_bye = bridge.last_setpoint_time
    assert wait_for(lambda: v.commander.watchdog_state == "shutdown", 2.5) is not None
    assert 1.98 <= time.monotonic() - t_bye <= 2.15


def test_mocap_stream_carries_the_true_pose(server):
    opts = server.scenario.pose_source.mocap
    with UdpMocapSource(*server.mocap_address) as mocap:
        time.sleep(1.2)
        poses = mocap.poses()
    assert len(poses) >= 0.8 * opts.rate_hz * 1.0
    t = np.array([p.t for p in poses])
    lags = np.array([p.t_receive - p.t for p in poses])
    assert np.all(np.diff(t) > 0)
    assert np.all(lags >= opts.lag_s - 1e-3) and np.median(lags) < opts.lag_s + 0.01
    p = np.array([x.p_BinW for x in poses])
    truth = server.vehicle.truth().p_BinW
    assert np.all(np.abs(p[-10:, :2] - truth[:2]) < 6 * opts.noise_std_m + 0.02)
    assert np.std(p[:, 0] - np.mean(p[:, 0])) < 3 * opts.noise_std_m + 0.01


def test_cflib_vehicle_telemetry_and_link_loss(tmp_path, record_property):
    box: dict[str, SimServer] = {}
    ready = threading.Event()
    stop = threading.Event()

    def on_ready(s: SimServer) -> None:
        box["server"] = s
        ready.set()

    thread = threading.Thread(
        target=serve,
        args=(load_scenario("hover_mocap"),),
        kwargs={"port": 0, "stop_event": stop, "on_ready": on_ready},
        daemon=True,
    )
    thread.start()
    assert ready.wait(10.0)
    server = box["server"]
    opts = CflibOptions(
        cache_dir=str(tmp_path), attitude_period_ms=20, imu_period_ms=20, battery_period_ms=100
    )
    vehicle = within(5.0, CflibVehicle(server.uri, opts).connect)
    record_property("cflib_vehicle_connect_s", vehicle.connect_time_s)
    msgs: list[object] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        vehicle.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
        msgs += vehicle.telemetry()
        time.sleep(0.01)
    elapsed = time.monotonic() - t0
    counts = Counter(type(m) for m in msgs)
    rates = {k.__name__: n / elapsed for k, n in counts.items()}
    record_property("telemetry_hz", rates)
    assert rates["Attitude"] == pytest.approx(50.0, rel=0.15)
    assert rates["ImuSample"] == pytest.approx(50.0, rel=0.15)
    assert rates["Battery"] == pytest.approx(10.0, rel=0.25)
    att = [m for m in msgs if isinstance(m, Attitude)]
    assert np.all(np.diff([m.t for m in att]) > 0)
    assert time.monotonic() - att[-1].t < 0.1  # host-clock stamps, not firmware uptime
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    assert np.linalg.norm(imu[-1].acc_B_m_s2) == pytest.approx(GRAVITY_M_S2, abs=0.5)  # at rest
    bat = [m for m in msgs if isinstance(m, Battery)][-1]
    assert bat.vbat_v == pytest.approx(server.vehicle.battery.vbat, abs=0.05)
    est = vehicle.clock_estimate()
    record_property("rtt_ms", None if est.rtt_s is None else est.rtt_s * 1000.0)
    assert est.rtt_s is not None and est.rtt_s < 0.02 and est.pings >= 10
    # the server goes away: a LinkError, not a hang
    stop.set()
    thread.join(3.0)
    assert not thread.is_alive()
    t_stop = time.monotonic()

    def drain() -> None:
        while time.monotonic() - t_stop < 3.0:
            vehicle.telemetry()
            time.sleep(0.01)

    with pytest.raises(LinkError, match="lost"):
        within(4.0, drain)
    record_property("link_loss_detect_s", time.monotonic() - t_stop)
    assert time.monotonic() - t_stop < 1.5
    with pytest.raises(LinkError):
        vehicle.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
    within(5.0, vehicle.close)


def test_servers_on_adjacent_ports_bind_disjoint_streams():
    """A swarm on consecutive CRTP ports (as cflib scans them): no side stream collides."""
    base = free_base_port(count=2)
    servers = []
    try:
        for port in (base, base + 1):
            servers.append(SimServer(load_scenario("hover_mocap"), port=port).start())
        for port, srv in zip((base, base + 1), servers, strict=True):
            assert srv.uri.endswith(f":{port}")
            assert srv.mocap_address[1] == side_ports(port)["mocap"]
            assert srv.truth_address[1] == side_ports(port)["truth"]
    finally:
        for srv in servers:
            srv.close()


def test_main_serve_prints_the_uri_and_rejects_bad_input(capsys):
    assert main_serve(["hover_mocap", "--port", "0", "--duration", "0.3", "--fast"]) == 0
    out = capsys.readouterr().out
    assert "udp://127.0.0.1:" in out and "mocap stream on udp" in out
    assert "served 0.3 s" in out
    with pytest.raises(ScenarioError):
        main_serve(["no_such_scenario"])
    with pytest.raises(ScenarioError):
        main_serve(["hover_mocap", "--duration", "-1"])
