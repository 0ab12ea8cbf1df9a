"""Contract: the unmodified cflib flies the ``cf2`` vehicle that ``nanoflie serve`` serves.

One :class:`SimServer` (``serve_cf2``) on the wall clock, one cflib client, module-wide. The
client does what a motion-capture user does: it selects the Kalman estimator, feeds the true
position through ``extpos`` at 100 Hz (the mocap stream, without its lag and noise) and
resets the estimator. Each test starts and ends on the floor. The tests are skipped, with the
reason, when the vehicle has no onboard stack (``Cf2Stack``) to fly.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

cflib_crtp = pytest.importorskip("cflib.crtp")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.mem import MemoryElement, Poly4D  # noqa: E402
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402
from cflib.positioning.motion_commander import MotionCommander  # noqa: E402
from cflib.positioning.position_hl_commander import PositionHlCommander  # noqa: E402
from cflib.utils.reset_estimator import reset_estimator  # noqa: E402
from hil_common import served, within  # noqa: E402

pytestmark = [pytest.mark.system, pytest.mark.slow]
cflib_crtp.init_drivers()
TOL_M = 0.05
HEIGHT_M = 0.5


class Flight:
    """The served vehicle, the linked client, and the extpos feed."""

    def __init__(self, srv, scf):
        self.srv, self.scf, self.cf = srv, scf, scf.cf
        self._stop = threading.Event()
        self._feed = threading.Thread(target=self._run, daemon=True)
        self._feed.start()

    def truth(self) -> tuple[float, np.ndarray]:
        with self.srv.lock:
            v = self.srv.vehicle
            return v.t, v.truth().p_BinW.copy()

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            _, p = self.truth()
            self.cf.extpos.send_extpos(*p)

    def settle(self, seconds: float) -> np.ndarray:
        """Positions sampled every 20 ms for ``seconds`` of wall time."""
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            out.append(self.truth()[1])
            time.sleep(0.02)
        return np.array(out)

    def close(self) -> None:
        self._stop.set()
        self._feed.join(1.0)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from nanoflie.crtp.cf2_bridge import find_stack
    from nanoflie.scenario import load_scenario

    sc = load_scenario("serve_cf2")
    with served(sc) as srv:
        if find_stack(srv.vehicle) is None:
            pytest.skip("the cf2 vehicle has no onboard Cf2Stack (vehicle.firmware.stack): "
                        "the current firmware's runtime is not in this tree")
        cf = Crazyflie(rw_cache=str(tmp_path_factory.mktemp("cache")))
        scf = SyncCrazyflie(srv.uri, cf=cf)
        within(5.0, scf.open_link)
        within(5.0, scf.wait_for_params)
        f = Flight(srv, scf)
        within(2.0, cf.param.set_value, "stabilizer.estimator", "2")
        time.sleep(0.2)
        within(15.0, reset_estimator, scf)
        yield f
        f.close()
        within(5.0, scf.close_link)


def test_motion_commander_takes_off_moves_forward_and_lands(flight, record_property):
    with MotionCommander(flight.scf, default_height=HEIGHT_M) as mc:
        up = flight.settle(1.0)[-10:].mean(axis=0)
        mc.forward(0.5, velocity=0.5)
        ahead = flight.settle(0.8)[-10:].mean(axis=0)
    down = flight.settle(1.0)[-1]
    record_property("takeoff_height_m", float(up[2]))
    record_property("forward_m", float(ahead[0] - up[0]))
    assert abs(up[2] - HEIGHT_M) < TOL_M
    assert abs(ahead[0] - up[0] - 0.5) < TOL_M and abs(ahead[2] - HEIGHT_M) < TOL_M
    assert down[2] < TOL_M


def test_position_hl_commander_flies_a_square(flight, record_property):
    _, p0 = flight.truth()
    corners = [(0.5, 0.0), (0.5, 0.5), (0.0, 0.5), (0.0, 0.0)]
    errors = []
    with PositionHlCommander(flight.scf, x=p0[0], y=p0[1], z=0.0, default_velocity=0.5,
                             default_height=HEIGHT_M) as pc:
        for dx, dy in corners:
            goal = np.array([p0[0] + dx, p0[1] + dy, HEIGHT_M])
            pc.go_to(*goal)
            got = flight.settle(1.0)[-5:].mean(axis=0)
            errors.append(float(np.linalg.norm(got - goal)))
    record_property("square_corner_errors_m", errors)
    assert max(errors) < TOL_M, errors
    assert flight.settle(1.0)[-1][2] < TOL_M


def _smoothstep_poly(distance: float, duration: float) -> list[float]:
    """Coefficients c0..c7 of d * (10 s^3 - 15 s^4 + 6 s^5), s = t / T."""
    T = duration
    return [0.0, 0.0, 0.0, 10 * distance / T**3, -15 * distance / T**4, 6 * distance / T**5,
            0.0, 0.0]


def test_uploaded_trajectory_is_flown(flight, record_property):
    cf, hl = flight.cf, flight.cf.high_level_commander
    (mem,) = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
    duration = 2.0
    mem.trajectory = [Poly4D(duration, Poly4D.Poly(_smoothstep_poly(0.4, duration)),
                             Poly4D.Poly([0.0] * 8), Poly4D.Poly([0.0] * 8),
                             Poly4D.Poly([0.0] * 8))]
    assert within(5.0, mem.write_data_sync)
    hl.define_trajectory(1, 0, 1)
    hl.takeoff(HEIGHT_M, 2.0)
    start = flight.settle(2.5)[-5:].mean(axis=0)
    hl.start_trajectory(1, 1.0, relative_position=True)
    end = flight.settle(duration + 0.7)[-5:].mean(axis=0)
    hl.land(0.0, 2.0)
    down = flight.settle(2.5)[-1]
    hl.stop()
    record_property("trajectory_dx_m", float(end[0] - start[0]))
    assert abs(end[0] - start[0] - 0.4) < TOL_M and abs(end[2] - HEIGHT_M) < TOL_M
    assert down[2] < TOL_M


def test_hover_setpoint_holds_height_and_extpos_holds_position(flight, record_property):
    cf = flight.cf
    samples = []
    for k in range(40):  # 4 s at 10 Hz: climb, then hold
        cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, min(0.4, 0.05 + 0.02 * k))
        samples.append(flight.truth()[1])
        time.sleep(0.1)
    held = np.array(samples[-15:])
    for _ in range(20):
        cf.commander.send_position_setpoint(held[0][0], held[0][1], 0.4, 0.0)
        samples.append(flight.truth()[1])
        time.sleep(0.1)
    pos = np.array(samples[-10:])
    goal = np.array([held[0][0], held[0][1], 0.4])
    rmse = float(np.sqrt(np.mean(np.sum((pos - goal) ** 2, axis=1))))
    for z in np.linspace(0.4, 0.0, 10):
        cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, float(z))
        time.sleep(0.1)
    cf.commander.send_stop_setpoint()
    cf.commander.send_notify_setpoint_stop()
    record_property("hover_height_rms_err_m", float(np.sqrt(np.mean((held[:, 2] - 0.4) ** 2))))
    record_property("extpos_hold_rmse_m", rmse)
    assert np.abs(held[:, 2] - 0.4).max() < TOL_M
    assert rmse < TOL_M


def test_a_passive_second_client_leaves_the_flight_alone(flight, tmp_path, record_property):
    """Issue 28, item 3: while this client hovers on the high-level commander and its extpos,
    a second cflib links and reads every param. Before, its link took the vehicle: the extpos
    were refused and the vehicle fell from 0.5 m to the floor."""
    hl, srv = flight.cf.high_level_commander, flight.srv
    hl.takeoff(HEIGHT_M, 2.0)
    flight.settle(2.5)
    refused_before = dict(srv.peer.stats().refused)
    scf2 = SyncCrazyflie(srv.uri, cf=Crazyflie(rw_cache=str(tmp_path)))
    within(10.0, scf2.open_link)
    within(10.0, scf2.wait_for_params)
    heights = flight.settle(2.0)[:, 2]
    stats = srv.peer.stats()
    within(5.0, scf2.close_link)  # its goodbye (0, 0, 0, 0) setpoint is refused: A flies on
    heights = np.concatenate([heights, flight.settle(1.0)[:, 2]])
    after = srv.peer.stats().refused
    hl.land(0.0, 2.0)
    down = flight.settle(2.5)[-1]
    hl.stop()
    record_property("height_while_the_second_client_read_m", [float(heights.min()),
                                                               float(heights.max())])
    assert np.abs(heights - HEIGHT_M).max() < TOL_M
    assert stats.refused == refused_before and stats.takeovers == 0
    assert after.get("setpoint", 0) == refused_before.get("setpoint", 0) + 1
    assert down[2] < TOL_M


def test_emergency_stop_cuts_the_motors_within_50_ms(flight, record_property):
    cf, srv = flight.cf, flight.srv
    for _ in range(20):
        cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.3)
        time.sleep(0.1)
    with srv.lock:
        assert any(srv.vehicle.pwm), "not flying before the stop"
    cf.supervisor.send_emergency_stop()
    stopped_t = None
    deadline = time.monotonic() + 2.0
    while stopped_t is None and time.monotonic() < deadline:
        with srv.lock:
            if not any(srv.vehicle.pwm):
                stopped_t = srv.vehicle.t
        time.sleep(0.0005)
    sent_t = srv.bridge.cf2.last_emergency_stop_t
    assert sent_t is not None and stopped_t is not None
    record_property("estop_to_motors_off_sim_ms", 1000.0 * (stopped_t - sent_t))
    assert stopped_t - sent_t < 0.050
    info = within(2.0, cf.supervisor.read_bitfield)
    assert info & (1 << 6) or not info & (1 << 1), f"supervisor.info {info:#x} after the stop"
