"""Firmware emulation: PID known answers, the X mixer, the commander and the cascade."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nanoflie.core.messages import Setpoint
from nanoflie.firmware.commander import Commander
from nanoflie.firmware.mixer import mix_x
from nanoflie.firmware.pid import PidGains, PidState, pid_step, saturate_int16, wrap_deg
from nanoflie.firmware.stabilizer import CF1_2014, CF2, AttitudeCommand, AttitudeRateController

pytestmark = pytest.mark.unit


def firmware_2014(errors, dt, kp, ki, kd, ilim):
    """pid.c (2014): deriv on the error, integral clamped before ki."""
    integ, prev, outs = 0.0, 0.0, []
    for e in errors:
        integ = max(-ilim, min(ilim, integ + e * dt))
        outs.append(kp * e + ki * integ + kd * (e - prev) / dt)
        prev = e
    return outs


def test_pid_matches_the_2014_firmware_formula():
    g = PidGains(3.5, 2.0, 0.1, 20.0)
    s = PidState()
    errors = [1.0, 2.0, -3.0, 0.5, 40.0, 40.0, -10.0]
    got = [pid_step(s, e, 0.0, 0.004, g, "error") for e in errors]
    assert got == pytest.approx(firmware_2014(errors, 0.004, 3.5, 2.0, 0.1, 20.0), rel=1e-12)


def test_pid_derivative_on_measurement_ignores_setpoint_steps():
    g = PidGains(0.0, 0.0, 1.0, 10.0)
    s = PidState()
    pid_step(s, 0.0, 1.0, 0.01, g, "measurement")
    out = pid_step(s, 50.0, 1.0, 0.01, g, "measurement")  # setpoint jumps, measurement still
    assert out == 0.0
    out = pid_step(s, 50.0, 1.5, 0.01, g, "measurement")
    assert out == pytest.approx(-50.0)


def test_integral_is_clamped_to_ilimit():
    g = PidGains(0.0, 1.0, 0.0, 2.0)
    s = PidState()
    for _ in range(1000):
        out = pid_step(s, 10.0, 0.0, 0.01, g)
    assert out == pytest.approx(2.0)


@given(st.floats(-1e4, 1e4))
def test_wrap_deg_range_and_equivalence(a):
    w = wrap_deg(a)
    assert -180.0 < w <= 180.0
    assert math.isclose(math.cos(math.radians(w)), math.cos(math.radians(a)), abs_tol=1e-9)


def test_rate_outputs_saturate_to_int16():
    assert saturate_int16(1e9) == 32767.0
    assert saturate_int16(-1e9) == -32767.0
    assert saturate_int16(12.7) == 12.0


def test_mixer_known_answer_and_signs():
    # m1 = T - r + p + y, m2 = T - r - p - y, m3 = T + r - p + y, m4 = T + r + p - y (r, p halved)
    assert mix_x(30000, 2000, 1000, 300) == (
        30000 - 1000 + 500 + 300,
        30000 - 1000 - 500 - 300,
        30000 + 1000 - 500 + 300,
        30000 + 1000 + 500 - 300,
    )
    m1, m2, m3, m4 = mix_x(30000, 1000, 0, 0)  # +roll: right motors (M1, M2) slower
    assert m1 < m4 and m2 < m3


def test_mixer_saturation_modes():
    clamp = mix_x(64000, 0, 6000, 0, "clamp")
    shift = mix_x(64000, 0, 6000, 0, "shift")
    assert clamp[0] == 65535 and clamp[1] == 61000
    assert shift[0] == 65535 and shift[0] - shift[1] == 6000  # attitude authority kept


def test_commander_thrust_lock_limits_and_watchdog():
    c = Commander()
    c.receive(Setpoint(0.0, 0.0, 0.0, 0.0, 40000), t=0.0)
    assert c.command(0.01).thrust == 0.0  # locked until a zero-thrust setpoint
    c.receive(Setpoint(0.02, 0.0, 0.0, 0.0, 0), t=0.02)
    c.receive(Setpoint(0.03, 5.0, 3.0, 10.0, 900), t=0.03)
    assert c.command(0.04).thrust == 0.0  # under 1000 reads as 0
    c.receive(Setpoint(0.05, 5.0, 3.0, 10.0, 65000), t=0.05)
    cmd = c.command(0.06)
    assert cmd.thrust == 60000.0 and cmd.roll_deg == 5.0
    assert cmd.pitch_deg == -3.0  # user +pitch (nose down) is firmware -pitch (nose up +)
    assert cmd.yawrate_deg_s == -10.0  # user clockwise is firmware negative
    lev = c.command(0.05 + 0.6)
    assert (lev.roll_deg, lev.pitch_deg, lev.yawrate_deg_s, lev.thrust) == (0.0, 0.0, 0.0, 60000.0)
    assert c.watchdog_state == "levelled"
    off = c.command(0.05 + 2.1)
    assert off.thrust == 0.0 and c.watchdog_state == "shutdown" and c.thrust_locked


def test_commander_drops_nan_setpoints():
    c = Commander()
    c.receive(Setpoint(0.0, 0.0, 0.0, 0.0, 0), t=0.0)
    c.receive(Setpoint(0.01, 1.0, 0.0, 0.0, 30000), t=0.01)
    c.receive(Setpoint(0.02, float("nan"), 0.0, 0.0, 30000), t=0.02)
    assert c.command(0.03).roll_deg == 1.0


@pytest.mark.parametrize("profile", [CF1_2014, CF2])
def test_cascade_pushes_towards_the_setpoint(profile):
    ctl = AttitudeRateController(profile)
    ctl.attitude_update(AttitudeCommand(10.0, 0.0, 0.0, 30000.0), 0.0, 0.0, 0.0)
    ctl.rate_update(0.0, 0.0, 0.0)
    m1, m2, m3, m4 = ctl.mix(30000.0)
    assert ctl.roll_rate_desired > 0
    assert m3 + m4 > m1 + m2  # right side down: left motors faster


def _vehicle(firmware: str, seed: int):
    from nanoflie.flight.sim import spawn_rngs
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

    sc = load_scenario("hover_mocap", [f"vehicle.firmware={firmware}"])
    world = World(sc.vehicle.model, sc.world, motor_time_constant_s=0.072)
    return SimCrazyflie(world, sc.vehicle, spawn_rngs(seed))


@pytest.mark.parametrize("firmware", ["cf1_2014", "cf2"])
def test_compiled_tick_equals_the_python_objects_bit_for_bit(firmware):
    """The compiled 500 Hz tick and the tick through the Python objects share their kernels;
    two vehicles with the same seed, one on each path, must fly the same bits."""
    import numpy as np

    from nanoflie.core.messages import Setpoint

    a, b = _vehicle(firmware, 4), _vehicle(firmware, 4)
    b.firmware.compiled = False  # every tick through the Python objects
    rng = np.random.default_rng(1)
    for v in (a, b):
        v.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
        v.step_until(0.6)  # gyro calibration at rest
    assert a.calibrator.calibrated and b.calibrator.calibrated
    for _ in range(60):
        roll, pitch, yawrate = rng.normal(0.0, 3.0, 3)
        thrust = int(rng.uniform(30000, 50000))
        for v in (a, b):
            v.send_setpoint(Setpoint(v.t, roll, pitch, yawrate, thrust))
            v.step_until(v.t + 0.02)
        assert a.pwm == b.pwm
        assert np.array_equal(a.data.qpos, b.data.qpos)
        assert np.array_equal(a.controller.pid, b.controller.pid)
        assert np.array_equal(a.fusion.s, b.fusion.s)
    assert max(a.pwm) > 0


def test_kernels_compiled_and_interpreted_give_the_same_bits():
    """numba compiles without fastmath: the kernels' Python source gives the same results."""
    import numpy as np

    from nanoflie.core.jit import ENABLED
    from nanoflie.firmware.mahony import mahony_euler, mahony_kernel
    from nanoflie.firmware.stabilizer import attitude_kernel, rate_kernel

    if not ENABLED:
        pytest.skip("numba is not installed or is disabled: only the Python path exists")
    rng = np.random.default_rng(2)
    ctl = AttitudeRateController(CF2)
    pid_c, out_c, pid_p, out_p = ctl.pid.copy(), ctl.out.copy(), ctl.pid.copy(), ctl.out.copy()
    s_c = np.array([1.0, 0, 0, 0, 0, 0, 0])
    s_p = s_c.copy()
    for _ in range(300):
        g = rng.normal(0.0, 50.0, 3).tolist()
        acc = rng.normal(0.0, 0.2, 3).tolist()
        acc[2] += 1.0
        cmd = rng.normal(0.0, 10.0, 6).tolist()
        for kern, s in ((mahony_kernel, s_c), (mahony_kernel.py_func, s_p)):
            kern(s, *g, *acc, 0.002, 0.8, 0.002)
        assert np.array_equal(s_c, s_p)
        assert mahony_euler(s_c) == mahony_euler.py_func(s_p)
        args = (*cmd, 0.002, False, False)
        attitude_kernel(pid_c, ctl.gains, out_c, *args)
        attitude_kernel.py_func(pid_p, ctl.gains, out_p, *args)
        rate_kernel(pid_c, ctl.gains, out_c, *g, 0.002, False)
        rate_kernel.py_func(pid_p, ctl.gains, out_p, *g, 0.002, False)
        assert np.array_equal(pid_c, pid_p) and np.array_equal(out_c, out_p)
