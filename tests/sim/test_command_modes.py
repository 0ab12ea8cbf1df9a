"""The simulated vehicle's public surface: command modes, state placement, telemetry."""

import numpy as np
import pytest

from nanoflie.core.messages import Setpoint

pytestmark = pytest.mark.unit


def _vehicle(firmware: str = "cf1_2014", seed: int = 4):
    from nanoflie.core.rng import RandomStreams
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

    sc = load_scenario("hover_mocap", [f"vehicle.firmware={firmware}"])
    world = World(sc.vehicle.model, sc.world, motor_time_constant_s=0.072)
    return SimCrazyflie(world, sc.vehicle, RandomStreams.spawn(seed))


def _calibrated_pair(firmware: str, mode: str):
    a, b = _vehicle(firmware), _vehicle(firmware)
    b.firmware.compiled = False
    for v in (a, b):
        v.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
        v.step_until(0.6)  # gyro calibration at rest
        assert v.calibrator.calibrated
        v.set_command_mode(mode)
    return a, b


@pytest.mark.parametrize("firmware", ["cf1_2014", "cf2"])
@pytest.mark.parametrize("mode", ["rates", "motors"])
def test_compiled_tick_equals_the_python_objects_in_every_mode(firmware, mode):
    """The compiled tick dispatches on the command mode; the Python path must fly the same bits."""
    a, b = _calibrated_pair(firmware, mode)
    rng = np.random.default_rng(3)
    for _ in range(40):
        rates = rng.normal(0.0, 20.0, 3)
        thrust = int(rng.uniform(30000, 45000))
        pwm = [int(x) for x in rng.uniform(30000, 45000, 4)]
        for v in (a, b):
            if mode == "motors":
                v.hold_motors(pwm)
            else:
                v.send_setpoint(Setpoint(v.t, *rates, thrust))
            v.step_until(v.t + 0.02)
        assert a.pwm == b.pwm
        assert np.array_equal(a.data.qpos, b.data.qpos)
        assert np.array_equal(a.controller.out, b.controller.out)
        assert np.array_equal(a.fusion.s, b.fusion.s)
    if mode == "motors":
        assert a.pwm == tuple(pwm)
    assert max(a.pwm) > 0


def test_rates_mode_puts_the_commanded_rates_into_the_rate_pid():
    v = _vehicle()
    v.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
    v.step_until(0.6)
    v.set_command_mode("rates")
    assert v.command_mode == "rates"
    v.send_setpoint(Setpoint(v.t, 30.0, 10.0, 5.0, 35000))
    v.step_until(v.t + 0.1)
    c = v.controller
    # The commander negates the wire's pitch and yaw rate (see envs.actions).
    assert (c.roll_rate_desired, c.pitch_rate_desired, c.yaw_rate_desired) == (30.0, -10.0, -5.0)


def test_bad_mode_and_bad_pwm_name_what_is_allowed():
    v = _vehicle()
    with pytest.raises(ValueError, match="attitude, rates, motors"):
        v.set_command_mode("angle")
    with pytest.raises(ValueError, match="four PWMs"):
        v.hold_motors([1, 2, 3])


def test_set_state_places_the_body_and_truth_reads_it_back():
    v = _vehicle()
    q = np.array([np.cos(0.2), 0.0, 0.0, np.sin(0.2)])
    v.set_state(p_BinW=(0.1, -0.2, 1.3), q_WtoB_wxyz=q, v_BinW=(0.5, 0.0, 0.0), omega_B=(0, 0, 1))
    s = v.truth()
    assert s.p_BinW.tolist() == [0.1, -0.2, 1.3]
    assert np.array_equal(s.q_WtoB_wxyz, q)
    assert s.v_BinW.tolist() == [0.5, 0.0, 0.0] and s.omega_B.tolist() == [0.0, 0.0, 1.0]
    t, p, q2 = v.truth_pose()
    assert t == v.t and np.array_equal(p, s.p_BinW) and np.array_equal(q2, q)
    body = v.world.vehicle_body
    assert np.allclose(v.data.xpos[body], [0.1, -0.2, 1.3])  # derived state recomputed


def test_stop_telemetry_keeps_the_link_load():
    v = _vehicle()
    load = v.downlink_bytes_s
    v.step_until(0.2)
    assert list(v.telemetry())
    v.stop_telemetry()
    v.step_until(0.6)
    list(v.telemetry())  # what was on the air when it stopped
    v.step_until(1.0)
    assert not list(v.telemetry()) and v.downlink_bytes_s == load
