"""The cf2 port's input guards (issue 28): no input may raise, hang, or reach the controller
or the Kalman state as NaN.

Pure functions first (``capAngle`` as the C loop computes it where that loop ends, the STM32's
float-to-int conversion), then the stack's entry points on a flying vehicle.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.firmware.cf2.controller import cap_angle
from nanoflie.firmware.cf2.guard import setpoint_nonfinite, to_int, wrap_deg
from nanoflie.firmware.cf2.stack import EINVAL, Cf2Stack
from nanoflie.firmware.cf2.types import Setpoint, StabMode

pytestmark = pytest.mark.unit

F = np.float32


def _c_cap_angle(a: np.float32) -> np.float32:
    """controller_pid.c's loop, verbatim (only for angles where it ends)."""
    while a > F(180.0):
        a = a - F(360.0)
    while a < F(-180.0):
        a = a + F(360.0)
    return a


@settings(max_examples=300, deadline=None)
@given(st.floats(-2e5, 2e5, width=32))
def test_wrap_is_the_c_loop_where_the_loop_ends(x):
    assert wrap_deg(F(x)) == _c_cap_angle(F(x))
    assert cap_angle(F(x)) == _c_cap_angle(F(x))


@pytest.mark.parametrize("x", [1e9, -1e9, 1e38, -1e38, 3.4028235e38, 2.0**33 + 16])
def test_wrap_ends_in_range_where_the_c_loop_never_does(x):
    y = cap_angle(F(x))
    assert -180.0 <= y <= 180.0


def test_wrap_of_nan_and_inf():
    assert math.isnan(cap_angle(F(math.nan)))  # the C returns it at once
    assert math.isnan(cap_angle(F(math.inf))) and math.isnan(cap_angle(F(-math.inf)))


def test_to_int_is_the_stm32_conversion():
    assert to_int(math.nan) == 0
    assert to_int(1e38) == 2**31 - 1 and to_int(-math.inf) == -(2**31)
    assert to_int(-2.7) == -2 and to_int(32767.9, -32767, 32767) == 32767


@pytest.fixture
def flying():
    """A stack in flight (the supervisor's view), hovering on a setpoint at 0.5 m."""
    s = Cf2Stack()
    s.start_airborne()
    sp = Setpoint()
    sp.mode.z, sp.position.z = StabMode.ABS, 0.5
    sp.mode.x = sp.mode.y = StabMode.VELOCITY
    sp.mode.yaw = StabMode.VELOCITY
    s.set_setpoint(0.0, sp)
    for k in range(1, 50):
        s.feed_imu((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
        s.tick(k * 0.002)
    s.take_console()
    return s


def _run(s: Cf2Stack, ticks: int = 200) -> None:
    t0 = s.t
    for k in range(1, ticks + 1):
        s.feed_imu((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
        s.tick(t0 + k * 0.002)


def _finite_inside(s: Cf2Stack) -> None:
    d = s.controller.attitude_desired
    assert all(math.isfinite(float(v)) for v in (d.roll, d.pitch, d.yaw))
    assert setpoint_nonfinite(s.commander.setpoint) is None
    assert np.isfinite(s.kalman.core.S).all()
    assert not s.faults, s.faults


@pytest.mark.parametrize("field", ["attitude_rate.yaw", "position.x", "velocity.x", "thrust",
                                   "attitude.roll", "attitude_quaternion.w"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_setpoint_is_refused_and_told_once(flying, field, bad):
    before = setpoint_nonfinite(flying.commander.setpoint), flying.commander.setpoint.position.z
    for _ in range(3):
        sp = Setpoint()
        group, _, name = field.rpartition(".")
        setattr(getattr(sp, group) if group else sp, name, bad)
        flying.set_setpoint(flying.t, sp)
    _run(flying)
    _finite_inside(flying)
    assert (None, flying.commander.setpoint.position.z) == before  # the old one stands
    assert flying.refused_inputs["setpoint"] == 3
    assert flying.take_console().count("refused a setpoint") == 1


def test_a_huge_yaw_rate_flies_without_hanging(flying):
    sp = Setpoint()
    sp.mode.z, sp.position.z = StabMode.ABS, 0.5
    sp.mode.yaw, sp.attitude_rate.yaw = StabMode.VELOCITY, 1e38
    flying.set_setpoint(flying.t, sp)
    _run(flying)  # the C's capAngle would never return
    assert -180.0 <= flying.controller.attitude_desired.yaw <= 180.0
    assert not flying.faults


def test_rpyt_with_nan_is_refused(flying):
    flying.receive_rpyt(flying.t, 0.0, 0.0, math.nan, 40000)
    _run(flying)
    _finite_inside(flying)
    assert flying.refused_inputs["RPYT setpoint"] == 1


@pytest.mark.parametrize("call", [
    lambda s: s.hl_takeoff(s.t, math.nan, 2.0, None),
    lambda s: s.hl_go_to(s.t, math.inf, 0.0, 0.5, 0.0, 2.0, False),
    lambda s: s.hl_spiral(s.t, 1.0, 0.1, 0.1, 0.0, math.nan),
    lambda s: s.hl_start_trajectory(s.t, 0, math.nan, False, False, False),
    lambda s: s.hl_land_with_velocity(s.t, 0.0, False, None, math.inf),
])
def test_hl_commands_with_non_finite_arguments_answer_einval(flying, call):
    assert call(flying) == EINVAL
    _run(flying)
    _finite_inside(flying)


def test_a_trajectory_of_nan_coefficients_disables_the_plan(flying):
    piece = struct.pack("<33f", *([math.nan] * 32), 2.0)  # poly4d: 8 x 4 coefficients, duration
    flying.trajectory_memory[: len(piece)] = piece
    assert flying.hl_define_trajectory(1, 0, 0, 1) == 0
    flying.commander.relax_priority()
    assert flying.hl_start_trajectory(flying.t, 1, 1.0, False, False, False) == 0
    _run(flying)
    _finite_inside(flying)
    assert flying.hl.planner.is_disabled()


def test_a_nan_extpos_never_reaches_the_kalman_state(flying):
    flying.estimator_param = 2
    _run(flying, 10)
    for k in range(50):
        flying.extpos(flying.t, 0.1, 0.0, 0.5)
        if k == 25:
            flying.extpos(flying.t, math.nan, 0.0, 0.5)
            flying.extpose(flying.t, 0.1, 0.0, 0.5, 0.0, 0.0, 0.0, math.inf)
        _run(flying, 5)
    _finite_inside(flying)
    assert flying.refused_inputs == {"external position": 1, "external pose": 1}
    assert abs(flying.state.position.x - 0.1) < 0.05


def test_a_poisoned_kalman_state_resets_instead_of_staying_nan(flying):
    flying.estimator_param = 2
    _run(flying, 10)
    flying.kalman.core.S[0] = math.nan  # however it got there
    for _ in range(10):
        _run(flying, 1)
        assert np.isfinite(flying.kalman.core.S).all()
        assert math.isfinite(flying.state.position.x)  # never externalized
    assert "State not finite, resetting" in flying.take_console()


def test_an_exception_in_the_tick_is_a_fault_not_a_crash(flying, monkeypatch):
    def boom(*args):
        raise ValueError("injected")

    monkeypatch.setattr(flying.controller, "update", boom)
    _run(flying, 3)
    assert flying.faults == {"ValueError": 3} and flying.motor_pwm == (0, 0, 0, 0)
    assert flying.take_console().count("firmware fault") == 1
    monkeypatch.undo()
    _run(flying, 3)
    assert flying.faults == {"ValueError": 3}
