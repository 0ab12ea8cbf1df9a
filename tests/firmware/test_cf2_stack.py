"""The current firmware's stack (``cf2`` profile) flying the simulated vehicle.

Each flight is a few simulated seconds of the Crazyflie 2.1 of ``hover_cf2_mocap``; the
positioning tests feed its onboard Kalman from the vehicle's own mocap (the mocap bridge).
"""

import math
import struct

import numpy as np
import pytest

from nanoflie.firmware.cf2.stack import PRIORITY_LOWLEVEL, Cf2Stack
from nanoflie.firmware.cf2.supervisor import State as Sup
from nanoflie.firmware.cf2.types import Setpoint, StabMode

pytestmark = pytest.mark.unit

HOVER_PWM = 36000  # the CF2.1's hover thrust on its Förster curve (about 55 %)


def _vehicle(*overrides: str, seed: int = 0):
    from nanoflie.core.rng import RandomStreams
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

    sc = load_scenario("hover_cf2_mocap", list(overrides))
    world = World(sc.vehicle.model, sc.world, motor_time_constant_s=0.072)
    return SimCrazyflie(world, sc.vehicle, RandomStreams.spawn(seed))


def _positioned_vehicle():
    """Calibrated, on the Kalman estimator fed by the mocap bridge, ready to fly."""
    v = _vehicle("vehicle.extpos_from_mocap=true")
    v.cf2_stack.estimator_param = 2  # what cflib's examples set
    v.step_until(1.5)
    assert v.cf2_stack.supervisor.state == Sup.READY_TO_FLY
    return v


def _rpy_deg(q_wxyz) -> tuple[float, float, float]:
    w, x, y, z = q_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def _rpyt(v, t_end: float, roll=0.0, pitch=0.0, yawrate=0.0, thrust=HOVER_PWM, hz=50.0):
    st = v.cf2_stack
    while v.t < t_end - 1e-9:
        st.receive_rpyt(v.t, roll, -pitch, yawrate, thrust)  # cflib negates pitch
        v.step_until(v.t + 1.0 / hz)


def _flying_on_rpyt(seed: int = 0):
    v = _vehicle(seed=seed)
    v.step_until(1.0)
    _rpyt(v, 1.1, thrust=0)  # release the thrust lock
    _rpyt(v, 2.0)
    assert v.cf2_stack.supervisor.state == Sup.FLYING
    return v


# -- the boot, the thrust lock and RPYT -------------------------------------------------------
def test_boot_banner_then_the_stabilizer_waits_for_the_calibration():
    v = _vehicle()
    st = v.cf2_stack
    assert st.firmware_version == "2026.08 (nanoflie sim)"  # the release, then the note
    assert st.device == "Crazyflie 2.1"
    text = st.take_console()
    assert text.startswith("SYS: ----------------------------\nSYS: Crazyflie 2.1 is up")
    assert "ESTIMATOR: Using Complementary (1) estimator\n" in text
    assert "STAB: Starting stabilizer loop" not in text
    v.step_until(1.0)
    assert v.calibrator.calibrated
    assert st.take_console() == "STAB: Starting stabilizer loop\n"
    assert st.take_console() == ""
    # auto-arming: the supervisor walks to "ready to fly" on its own
    assert st.supervisor.state == Sup.READY_TO_FLY
    assert st.supervisor_info & 0x000E == 0x000E  # armed, auto-arm, can fly


def test_thrust_lock_holds_the_motors_until_a_zero_thrust_packet():
    v = _vehicle()
    v.step_until(1.0)
    _rpyt(v, 1.5, thrust=40000)
    assert v.pwm == (0, 0, 0, 0)
    _rpyt(v, 1.52, thrust=0)
    _rpyt(v, 1.8, thrust=40000)
    assert min(v.pwm) > 0


def test_rpyt_through_the_stack_holds_the_commanded_attitude():
    v = _flying_on_rpyt()
    _rpyt(v, 3.0, roll=5.0, pitch=4.0)
    st = v.cf2_stack
    roll, pitch, _ = _rpy_deg(v.truth().q_WtoB_wxyz)
    # cflib's +pitch is nose down; the firmware's legacy pitch is +nose up; the true ZYX
    # pitch about y (left) is +nose down
    assert st.state.attitude.roll == pytest.approx(5.0, abs=1.0)
    assert st.state.attitude.pitch == pytest.approx(-4.0, abs=1.0)
    # the complementary filter reads the accelerating body's thrust as gravity: the true
    # angles lead the estimate by a degree or two after a second of banking
    assert roll == pytest.approx(5.0, abs=3.0) and roll > st.state.attitude.roll
    assert pitch == pytest.approx(4.0, abs=3.0)
    y0, d0 = st.state.attitude.yaw, float(st.controller.attitude_desired.yaw)
    _rpyt(v, 4.0, yawrate=30.0)
    # the legacy yaw rate is inverted: +30 deg/s from cflib turns clockwise (yaw decreases);
    # the firmware integrates it into the yaw setpoint, which the yaw PID follows
    assert float(st.controller.attitude_desired.yaw) - d0 == pytest.approx(-30.0, abs=1.0)
    assert -36.0 < st.state.attitude.yaw - y0 < -18.0


# -- generic and high-level setpoints on the Kalman estimator ---------------------------------
def test_hover_setpoint_holds_height_on_the_kalman():
    v = _positioned_vehicle()
    st = v.cf2_stack
    sp = Setpoint()
    sp.mode.x = sp.mode.y = StabMode.VELOCITY
    sp.velocity_body = True
    sp.mode.z = StabMode.ABS
    sp.position.z = 0.4
    sp.mode.yaw = StabMode.VELOCITY
    zs = []
    while v.t < 6.0:
        st.set_setpoint(v.t, sp, PRIORITY_LOWLEVEL)
        v.step_until(v.t + 0.02)
        if v.t > 4.5:
            zs.append(v.truth().p_BinW[2])
    assert np.max(np.abs(np.array(zs) - 0.4)) < 0.05
    assert np.hypot(*v.truth().p_BinW[:2]) < 0.15


def test_hl_takeoff_go_to_land_reaches_each_goal_within_5_cm():
    v = _positioned_vehicle()
    st = v.cf2_stack
    assert st.hl_takeoff(v.t, 0.5, 2.0, None) == 0
    v.step_until(4.5)
    assert np.linalg.norm(v.truth().p_BinW - [0.0, 0.0, 0.5]) < 0.05
    assert st.supervisor_info & 0x0100  # the HL commander flies
    assert st.hl_go_to(v.t, 0.3, 0.2, 0.5, 0.0, 2.0, relative=False) == 0
    v.step_until(7.5)
    assert np.linalg.norm(v.truth().p_BinW - [0.3, 0.2, 0.5]) < 0.05
    assert st.supervisor_info & 0x0200  # finished
    assert st.hl_land(v.t, 0.0, 2.0, None) == 0
    v.step_until(10.0)
    assert v.truth().p_BinW[2] < 0.05
    assert v.pwm == (0, 0, 0, 0)  # landing ends in the idle planner: the null setpoint


def _poly4d(T: float, dx: float, z: float) -> bytes:
    """One poly4d piece: x from 0 to dx on a minimum-jerk quintic, constant z and yaw 0."""
    cx = [0.0, 0.0, 0.0, 10 * dx / T**3, -15 * dx / T**4, 6 * dx / T**5, 0.0, 0.0]
    cy = [0.0] * 8
    cz = [z] + [0.0] * 7
    cyaw = [0.0] * 8
    return struct.pack("<33f", *cx, *cy, *cz, *cyaw, T)


def test_uploaded_polynomial_trajectory_is_flown():
    v = _positioned_vehicle()
    st = v.cf2_stack
    st.hl_takeoff(v.t, 0.5, 2.0, None)
    v.step_until(4.5)
    st.trajectory_memory[0:132] = _poly4d(3.0, 0.4, 0.5)
    assert st.hl_define_trajectory(1, 0, 0, 1) == 0
    assert st.hl_define_trajectory(31, 0, 0, 1) == 8  # ENOEXEC: 31 slots
    assert st.hl_start_trajectory(v.t, 1, 1.0, False, False, False) == 0
    t0 = v.t
    v.step_until(t0 + 1.5)
    # the setpoint is the polynomial (half way at half time); the PID follows it with a lag
    # (no velocity feed-forward in the firmware's position loop)
    assert st.setpoint.position.x == pytest.approx(0.2, abs=0.01)
    assert st.setpoint.velocity.x == pytest.approx(0.25, abs=0.01)
    assert 0.03 < v.truth().p_BinW[0] < 0.2
    v.step_until(t0 + 3.5)
    assert np.linalg.norm(v.truth().p_BinW - [0.4, 0.0, 0.5]) < 0.05
    assert st.supervisor_info & 0x0200


def test_extpos_fed_kalman_holds_position(record_property):
    v = _positioned_vehicle()
    st = v.cf2_stack
    st.hl_takeoff(v.t, 0.5, 2.0, None)
    v.step_until(5.0)
    err, est = [], []
    while v.t < 8.0:
        v.step_until(v.t + 0.01)
        p = v.truth().p_BinW
        err.append(p - [0.0, 0.0, 0.5])
        s = st.state.position
        est.append([s.x - p[0], s.y - p[1], s.z - p[2]])
    rmse = float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))
    est_rmse = float(np.sqrt(np.mean(np.sum(np.square(est), axis=1))))
    record_property("hover_rmse_cm", round(100 * rmse, 2))
    record_property("estimate_rmse_cm", round(100 * est_rmse, 2))
    assert rmse < 0.04
    assert est_rmse < 0.01
    assert v.mocap_bridge.sent > 600  # 100 Hz from t = 0


def test_hl_spiral_flies_a_quarter_arc_from_the_last_setpoint():
    v = _positioned_vehicle()
    st = v.cf2_stack
    assert st.hl_takeoff(v.t, 0.5, 2.0, None) == 0
    v.step_until(4.5)
    # a quarter turn counter-clockwise, forward, r = 0.3 m, climbing 0.2 m in 3 s: from
    # (0, 0, 0.5) at yaw 0 about the centre (0, 0.3) to (0.3, 0.3, 0.7) at yaw 90 deg
    assert st.hl_spiral(v.t, math.pi / 2, 0.3, 0.3, 0.2, 3.0) == 0
    t0, radii = v.t, []
    while v.t < t0 + 3.0 - 1e-9:
        v.step_until(v.t + 0.1)
        p = st.setpoint.position
        radii.append(math.hypot(p.x - 0.0, p.y - 0.3))
    assert radii == pytest.approx([0.3] * len(radii), abs=0.01)  # the spline hugs the arc
    assert st.setpoint.attitude.yaw == pytest.approx(90.0, abs=0.5)
    v.step_until(t0 + 4.5)
    assert np.linalg.norm(v.truth().p_BinW - [0.3, 0.3, 0.7]) < 0.05
    assert st.state.attitude.yaw == pytest.approx(90.0, abs=5.0)
    assert st.supervisor_info & 0x0200  # finished


def test_hl_spiral_answers_ebusy_while_the_supervisor_blocks_the_commander():
    st = Cf2Stack()
    st.hl.block(True)  # what the stabilizer loop does while the vehicle cannot fly
    assert st.hl_spiral(0.0, 1.0, 0.5, 0.5, 0.0, 3.0) == 16  # EBUSY
    st.hl.block(False)
    assert st.hl_spiral(0.0, 1.0, 0.5, 0.5, 0.0, 3.0) == 0


# -- the barometer on the complementary estimator --------------------------------------------
def _hand(v, goal_m: float) -> None:
    """A hand holding the vehicle level at ``goal_m``: its weight plus a critically damped
    25 /s^2 spring on the free joint, and damping on its rotation."""
    d, va = v.data, v.airframe._va
    tr = v.truth()
    d.qfrc_applied[va + 2] = v.mass * (9.81 + 25.0 * (goal_m - tr.p_BinW[2]) - 10.0 * tr.v_BinW[2])
    d.qfrc_applied[va + 3 : va + 6] = -2e-4 * d.qvel[va + 3 : va + 6]


def test_complementary_z_follows_the_barometer_when_lifted_to_1_m(record_property):
    from nanoflie.firmware.cf2.baro_driver import scale_baro
    from nanoflie.sim.sensors.baro import pressure_at_asl_pa

    v = _vehicle()
    st = v.cf2_stack
    assert st.estimator == 1  # the CF2 default without a positioning deck
    v.step_until(1.5)
    rec = []  # (t, stateEstimate.z, true height)
    while v.t < 4.0 - 1e-9:
        if v.t >= 2.0:  # lift from the floor to 1 m in a second, then hold
            _hand(v, min(1.0, 0.0125 + (v.t - 2.0)))
        v.step_until(v.t + 0.01)
        rec.append((v.t, st.state.position.z, v.truth().p_BinW[2]))
    r = np.array(rec)
    floor, top = r[(r[:, 0] > 1.6) & (r[:, 0] <= 2.0)], r[r[:, 0] > 3.5]
    # the firmware's z is the altitude above its fixed 1015.7 mbar reference: ~21 m here
    p_floor = float(pressure_at_asl_pa(floor[:, 2].mean()))
    assert floor[:, 1].mean() == pytest.approx(scale_baro(p_floor, 22.0).asl_m, abs=0.15)
    lift_est = top[:, 1].mean() - floor[:, 1].mean()
    lift_true = top[:, 2].mean() - floor[:, 2].mean()
    record_property("baro_lift_error_cm", round(100 * (lift_est - lift_true), 1))
    assert lift_true > 0.9
    # 1 Pa is 8.3 cm; the reading's 1.2 Pa rms noise (50 Hz) leaves ~3 cm rms after the 0.9
    # IIR at 100 Hz, and the difference of the two window means spread by 3.5 cm over seeds
    assert lift_est == pytest.approx(lift_true, abs=0.10)
    est_h = top[:, 1] - floor[:, 1].mean()
    assert np.max(np.abs(est_h - (top[:, 2] - floor[:, 2].mean()))) < 0.2
    logs = {x.name: x for x in st.variables()[0]}
    assert logs["stateEstimate.z"].get() == st.state.position.z
    assert logs["baro.asl"].get() == st.sensors.baro_asl  # what the estimator was fed
    assert logs["baro.pressure"].get() == pytest.approx(
        float(pressure_at_asl_pa(top[:, 2].mean())) / 100.0, abs=0.1
    )


def test_hl_commands_answer_ebusy_before_the_supervisor_lets_it_fly():
    v = _vehicle()
    assert v.cf2_stack.hl_takeoff(v.t, 0.5, 2.0, None) == 0  # not blocked before the loop
    v.step_until(0.9)  # the stabilizer loop runs, the supervisor is not ready yet
    st = v.cf2_stack
    if st.supervisor.state != Sup.READY_TO_FLY:
        assert st.hl_takeoff(v.t, 0.5, 2.0, None) == 16  # EBUSY


# -- the supervisor -----------------------------------------------------------------------------
def test_emergency_stop_cuts_the_motors_within_50_ms():
    v = _flying_on_rpyt()
    st = v.cf2_stack
    assert min(v.pwm) > 0
    t_stop = v.t
    st.emergency_stop(t_stop)
    while max(v.pwm) > 0:
        st.receive_rpyt(v.t, 0.0, 0.0, 0.0, HOVER_PWM)
        v.step_until(v.t + 0.002)
        assert v.t - t_stop <= 0.05
    _rpyt(v, v.t + 0.2)
    assert v.pwm == (0, 0, 0, 0)
    assert st.supervisor.state == Sup.LOCKED
    assert st.supervisor_info & 0x0040
    assert "SUP: Locked, reboot required" in st.take_console()


def test_emergency_stop_watchdog_stops_when_its_pings_end():
    v = _flying_on_rpyt()
    st = v.cf2_stack
    st.emergency_stop_watchdog(v.t)
    t_ping = v.t
    _rpyt(v, t_ping + 0.9)
    assert min(v.pwm) > 0
    _rpyt(v, t_ping + 1.1)
    assert v.pwm == (0, 0, 0, 0)


def test_commander_watchdog_levels_then_stops_and_locks():
    v = _flying_on_rpyt()
    _rpyt(v, 2.5, roll=3.0)
    st = v.cf2_stack
    t_last = v.t
    v.step_until(t_last + 0.4)
    assert st.supervisor.state == Sup.FLYING
    assert st.setpoint.attitude.roll == 3.0
    v.step_until(t_last + 0.6)
    assert st.supervisor.state == Sup.WARNING_LEVEL_OUT
    assert st.setpoint.attitude.roll == 0.0 and st.setpoint.thrust == HOVER_PWM
    assert min(v.pwm) > 0
    v.step_until(t_last + 1.9)
    assert min(v.pwm) > 0
    v.step_until(t_last + 2.1)
    assert v.pwm == (0, 0, 0, 0)
    assert st.supervisor.state in (Sup.EXCEPT_FREE_FALL, Sup.LOCKED)


def _synthetic_stack_flying() -> tuple[Cf2Stack, float]:
    """A stack on synthetic IMU samples (no physics), flying on a constant RPYT."""
    s = Cf2Stack()
    t = 0.0
    s.receive_rpyt(t, 0.0, 0.0, 0.0, 0)
    for k in range(1, 300):
        t = k * 0.002
        s.feed_imu((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
        s.receive_rpyt(t, 0.0, 0.0, 0.0, HOVER_PWM)
        s.tick(t)
    assert s.supervisor.state == Sup.FLYING
    return s, t


def _run(s: Cf2Stack, t: float, seconds: float, acc=(0.0, 0.0, 1.0)) -> float:
    for _ in range(int(round(seconds / 0.002))):
        t += 0.002
        s.feed_imu(acc, (0.0, 0.0, 0.0))
        s.receive_rpyt(t, 0.0, 0.0, 0.0, HOVER_PWM)
        s.tick(t)
    return t


def test_tumble_in_flight_is_a_crash_until_recovered():
    s, t = _synthetic_stack_flying()
    t = _run(s, t, 0.08, acc=(0.0, 0.0, -1.0))  # upside down: over 100 ms is a tumble
    assert s.supervisor.state == Sup.FLYING
    t = _run(s, t, 0.1, acc=(0.0, 0.0, -1.0))
    assert s.supervisor.state == Sup.CRASHED
    assert s.motor_pwm == (0, 0, 0, 0)
    assert s.supervisor_info & 0x00A0 == 0x00A0  # tumbled, crashed
    assert not s.recover(t)  # still tumbled
    t = _run(s, t, 0.1)  # level again
    assert not s.supervisor.is_tumbled and s.supervisor.state == Sup.CRASHED
    assert s.recover(t)
    t = _run(s, t, 0.3)
    assert s.supervisor.state in (Sup.READY_TO_FLY, Sup.FLYING)
    assert "SUP: Crashed, recovery required" in s.take_console()


def test_a_tilt_over_60_degrees_for_a_second_is_a_tumble():
    s, t = _synthetic_stack_flying()
    tilt = (math.sin(math.radians(70)), 0.0, math.cos(math.radians(70)))
    t = _run(s, t, 0.9, acc=tilt)
    assert s.supervisor.state == Sup.FLYING
    t = _run(s, t, 0.2, acc=tilt)
    assert s.supervisor.state == Sup.CRASHED


def test_stop_param_locks_and_arming_requests_follow_the_firmware():
    s, t = _synthetic_stack_flying()
    assert s.arm(t, True)  # already armed: accepted, nothing changes
    assert not Cf2Stack().arm(0.0, True)  # not past the pre-flight checks
    params = {p.name: p for p in s.variables()[1]}
    params["stabilizer.stop"].set(1)
    t = _run(s, t, 0.1)
    assert s.supervisor.state == Sup.LOCKED and s.motor_pwm == (0, 0, 0, 0)


# -- variables ----------------------------------------------------------------------------------
def test_variables_carry_the_firmware_names_and_switch_the_estimator():
    s, t = _synthetic_stack_flying()
    logs, params = s.variables()
    names = [v.name for v in logs]
    assert len(names) == len(set(names))
    for n in (
        "stateEstimate.x",
        "stateEstimate.qw",
        "kalman.stateX",
        "kalman.varPX",
        "supervisor.info",
        "sys.canfly",
        "sys.isFlying",
        "sys.isTumbled",
        "stabilizer.thrust",
        "ctrltarget.yaw",
        "motor.m1req",
        "controller.ctr_yaw",
    ):
        assert n in names, n
    p = {v.name: v for v in params}
    assert len(p) == len(params)
    for n in (
        "stabilizer.estimator",
        "stabilizer.controller",
        "commander.enHighLevel",
        "hlCommander.vtoff",
        "hlCommander.vland",
        "kalman.resetEstimation",
        "locSrv.extPosStdDev",
        "locSrv.extQuatStdDev",
        "kalman.pNAcc_xy",
    ):
        assert n in p, n
    assert p["locSrv.extPosStdDev"].get() == pytest.approx(0.01)
    info = next(v for v in logs if v.name == "supervisor.info")
    assert info.ctype == "uint16_t" and int(info.get()) == s.supervisor_info
    p["stabilizer.estimator"].set(2)
    t = _run(s, t, 0.01)
    assert s.estimator == 2
    assert "ESTIMATOR: Using Kalman (2) estimator" in s.take_console()


def test_the_mocap_bridge_is_validated_and_cf1_has_no_stack():
    from nanoflie.core.errors import ScenarioError
    from nanoflie.scenario import load_scenario

    with pytest.raises(ScenarioError, match="extpos_from_mocap needs vehicle.firmware: cf2"):
        load_scenario("hover_mocap", ["vehicle.extpos_from_mocap=true"])
    with pytest.raises(ScenarioError, match="extpos_mocap.rate_hz"):
        load_scenario("hover_cf2_mocap", ["vehicle.extpos_mocap.rate_hz=0"])
    v = _vehicle("vehicle.firmware=cf1_2014")
    assert v.cf2_stack is None and v.mocap_bridge is None


# -- the Kalman estimator alone -----------------------------------------------------------------
def _kalman_at_rest(seconds: float, ext, flying=False):
    from nanoflie.firmware.cf2.kalman import KalmanEstimator

    log: list[str] = []
    k = KalmanEstimator(0, log.append)
    for i in range(1, int(round(seconds / 0.002)) + 1):
        k.add_imu((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
        if ext is not None and i % 5 == 0:
            k.enqueue_position(*ext, 0.01)
        k.step(2 * i, flying)
    return k, log


def test_kalman_converges_on_external_positions_and_resets_out_of_bounds():
    k, log = _kalman_at_rest(1.0, (1.0, -0.5, 0.3))
    s = k.state
    assert (s.position.x, s.position.y, s.position.z) == pytest.approx((1.0, -0.5, 0.3), abs=2e-3)
    assert k.core.P[0, 0] < 1e-3 and log == []
    assert s.attitude_quaternion.w == pytest.approx(1.0, abs=1e-6)
    k2, log2 = _kalman_at_rest(0.2, (150.0, 0.0, 0.0))  # past kalman.maxPos (100 m)
    assert log2 == ["ESTKALMAN: State out of bounds, resetting\n"]
    k2.reset_estimation = 1
    k2.step(1000, False)
    assert k2.core.P[0, 0] == pytest.approx(100.0)  # 100 m initial std, bounded to 100


def test_kalman_pose_update_corrects_the_yaw():
    from nanoflie.firmware.cf2.kalman import KalmanEstimator

    k = KalmanEstimator(0)
    yaw = math.radians(20.0)
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    for i in range(1, 1001):
        k.add_imu((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
        if i % 5 == 0:
            k.enqueue_pose((0.0, 0.0, 0.0), q, 0.01, 4.5e-3)
        k.step(2 * i, True)  # flying: no attitude reversion towards the initial yaw
    assert k.state.attitude.yaw == pytest.approx(20.0, abs=0.5)
