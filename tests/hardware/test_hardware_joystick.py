"""The joystick's mode state machine (thesis sec. 6.2), without a pad."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.hardware.joystick import (
    JoystickInput,
    JoystickModes,
    JoystickOptions,
    apply_deadzone,
    select_mode,
)

pytestmark = pytest.mark.unit

OPTS = JoystickOptions()


@pytest.mark.parametrize(
    ("deadman", "pose_valid", "mode"),
    [
        (0.0, False, "failsafe"),
        (0.0, True, "failsafe"),
        (0.5, False, "manual"),
        (0.5, True, "manual"),
        (1.0, False, "altitude_hold"),
        (1.0, True, "autonomous"),
    ],
)
def test_dead_man_pressure_selects_the_mode(deadman, pose_valid, mode):
    modes = JoystickModes(OPTS)
    cmd = modes.update(JoystickInput(0.0, throttle=0.8, deadman=deadman), pose_valid)
    assert cmd.mode == mode == modes.mode
    if mode in ("failsafe", "manual"):
        assert cmd.setpoint is not None
    else:
        assert cmd.setpoint is None


def test_failsafe_blocks_all_input():
    cmd = JoystickModes(OPTS).update(JoystickInput(0.0, 1.0, 1.0, 1.0, 1.0, deadman=0.0))
    sp = cmd.setpoint
    assert (sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust) == (0.0, 0.0, 0.0, 0)


def test_manual_scales_sticks_to_the_limits():
    cmd = JoystickModes(OPTS).update(JoystickInput(0.0, 1.0, -1.0, 1.0, 1.0, deadman=0.5))
    sp = cmd.setpoint
    assert sp.roll_deg == pytest.approx(OPTS.max_angle_deg)
    assert sp.pitch_deg == pytest.approx(-OPTS.max_angle_deg)
    assert sp.yawrate_deg_s == pytest.approx(OPTS.max_yawrate_deg_s)
    assert sp.thrust == OPTS.max_thrust


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=40), st.floats(0.005, 0.05))
def test_thrust_never_drops_faster_than_the_limit(throttles, dt):
    modes = JoystickModes(OPTS)
    prev = None
    for i, a in enumerate(throttles):
        sp = modes.update(JoystickInput(i * dt, throttle=a, deadman=0.5)).setpoint
        if prev is not None:
            assert prev - sp.thrust <= OPTS.thrust_drop_per_s * dt + 1.0
        prev = sp.thrust


def test_thrust_limit_lets_a_cut_throttle_decay_and_failsafe_cuts_at_once():
    modes = JoystickModes(OPTS)
    modes.update(JoystickInput(0.0, throttle=1.0, deadman=0.5))
    sp = modes.update(JoystickInput(0.1, throttle=0.0, deadman=0.5)).setpoint
    assert sp.thrust == pytest.approx(OPTS.max_thrust - 0.1 * OPTS.thrust_drop_per_s, abs=1)
    assert modes.update(JoystickInput(0.11, throttle=0.0, deadman=0.0)).setpoint.thrust == 0


def test_trim_set_from_sticks_added_and_reset():
    modes = JoystickModes(OPTS)
    stick = 0.5
    expect = apply_deadzone(stick, OPTS.deadzone) * OPTS.max_angle_deg
    modes.update(JoystickInput(0.0, roll=stick, deadman=0.5, buttons=frozenset({"set_trim"})))
    # held button: no second application
    modes.update(JoystickInput(0.01, roll=stick, deadman=0.5, buttons=frozenset({"set_trim"})))
    assert modes.trim_roll_deg == pytest.approx(expect)
    sp = modes.update(JoystickInput(0.02, deadman=0.5, throttle=0.5)).setpoint
    assert sp.roll_deg == pytest.approx(expect)
    modes.update(JoystickInput(0.03, deadman=0.5, buttons=frozenset({"trim_up"})))
    assert modes.trim_pitch_deg == pytest.approx(OPTS.trim_step_deg)
    modes.update(JoystickInput(0.04, deadman=0.5, buttons=frozenset({"reset_trim"})))
    assert (modes.trim_roll_deg, modes.trim_pitch_deg) == (0.0, 0.0)


def test_waypoint_buttons_step_once_per_press_in_autonomous():
    modes = JoystickModes(OPTS)
    steps = []
    presses = [{"next_waypoint"}, {"next_waypoint"}, set(), {"next_waypoint"}, {"prev_waypoint"}]
    for i, held in enumerate(presses):
        inp = JoystickInput(i * 0.01, throttle=0.5, deadman=1.0, buttons=frozenset(held))
        steps.append(modes.update(inp, pose_valid=True).waypoint_step)
    assert steps == [1, 0, 0, 1, -1]


def test_altitude_hold_throttle_moves_the_target():
    modes = JoystickModes(OPTS)
    up = modes.update(JoystickInput(0.0, throttle=1.0, deadman=1.0)).altitude_rate_m_s
    mid = modes.update(JoystickInput(0.01, throttle=0.5, deadman=1.0)).altitude_rate_m_s
    down = modes.update(JoystickInput(0.02, throttle=0.0, deadman=1.0)).altitude_rate_m_s
    assert (up, mid, down) == (pytest.approx(OPTS.max_climb_m_s), 0.0,
                               pytest.approx(-OPTS.max_climb_m_s))


def test_autonomous_sticks_move_the_goal_in_the_flight_direction():
    cmd = JoystickModes(OPTS).update(
        JoystickInput(0.0, roll=1.0, pitch=1.0, throttle=0.5, deadman=1.0), pose_valid=True
    )
    vx, vy, vz = cmd.goal_velocity_m_s
    assert vx == pytest.approx(OPTS.max_goal_speed_m_s)  # stick forward: +x
    assert vy == pytest.approx(-OPTS.max_goal_speed_m_s)  # stick right: -y (Y is left)
    assert vz == 0.0


@given(st.floats(-2.0, 2.0), st.floats(0.0, 0.4))
def test_deadzone_is_odd_bounded_and_monotone(x, dz):
    y = apply_deadzone(x, dz)
    assert -1.0 <= y <= 1.0
    assert apply_deadzone(-x, dz) == pytest.approx(-y)
    assert apply_deadzone(min(1.0, abs(x) + 0.01), dz) >= abs(y) - 1e-12
    if abs(x) <= dz:
        assert y == 0.0


def test_select_mode_thresholds():
    assert select_mode(OPTS.half_press - 1e-6, True, OPTS) == "failsafe"
    assert select_mode(OPTS.half_press, True, OPTS) == "manual"
    assert select_mode(OPTS.full_press, False, OPTS) == "altitude_hold"
