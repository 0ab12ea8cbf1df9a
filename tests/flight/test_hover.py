"""Closed-loop flights that assert error bounds."""

import numpy as np
import pytest

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.flight

SHORT = [
    "mission.takeoff.settle_s=6",
    "mission.segments=[{goal: [0, 0, 1], duration_s: 20, record: hover}]",
]


def test_thesis_controller_hovers_on_mocap():
    m = compute_metrics(fly(load_scenario("hover_mocap", SHORT), seed=3))
    assert m["stable"]
    assert m["hover"]["rmse_cm"]["xyz"] < 11.0  # thesis: 7.0
    assert m["hover"]["rmse_cm"]["z"] < 2.0  # thesis: 0.6
    assert m["hover"]["max_cm"]["xyz"] < 35.0


def test_predictive_controller_survives_100ms_lag():
    sc = load_scenario("hover_mocap_lag100", SHORT + ["controller.kind=predictive"])
    m = compute_metrics(fly(sc, seed=3))
    assert m["stable"]
    assert m["hover"]["rmse_cm"]["xyz"] < 25.0


def test_battery_drains_and_hover_throttle_rises():
    sc = load_scenario("hover_mocap", SHORT)
    r = fly(sc, seed=0)
    a = r.log.arrays()
    hover = a["record"] == "hover"
    thr = a["thrust_frac"][hover]
    assert a["vbat"][-1] < a["vbat"][hover][0]
    n = len(thr) // 4
    assert np.mean(thr[-n:]) > np.mean(thr[:n])
    assert 0.75 < np.mean(thr) < 0.92  # thesis fig. 7.2: ~90 % with the payload


def test_watchdog_cuts_motors_when_setpoints_stop():
    from nanoflie.core.messages import Setpoint
    from nanoflie.flight.sim import spawn_rngs
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

    sc = load_scenario("hover_mocap")
    v = SimCrazyflie(
        World(sc.vehicle.model, sc.world, motor_time_constant_s=0.072), sc.vehicle, spawn_rngs(0)
    )
    v.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
    v.step_until(0.4)
    for _ in range(50):
        v.send_setpoint(Setpoint(v.t, 0.0, 0.0, 0.0, 40000))
        v.step_until(v.t + 0.01)
    assert min(v.pwm) > 0
    t_last = v.t
    v.step_until(t_last + 0.45)
    assert v.commander.watchdog_state == "active"
    v.step_until(t_last + 0.6)
    assert v.commander.watchdog_state == "levelled" and min(v.pwm) > 0
    v.step_until(t_last + 2.1)
    assert v.commander.watchdog_state == "shutdown" and max(v.pwm) == 0


def test_take_off_away_from_the_origin_is_level():
    """External forces act at the centre of mass: the spawn position must not add a lever arm
    (it once did: a start at (0.5, -0.5) flipped the vehicle at take-off)."""
    sc = load_scenario(
        "hover_mocap",
        [
            "world.start_p=[0.5, -0.5, 0]",
            "mission.takeoff.settle_s=4",
            "mission.segments=[{goal: [0.5, -0.5, 1], duration_s: 4, record: hover}]",
        ],
    )
    r = fly(sc, seed=0)
    assert r.stable, r.failure
    q = r.log.arrays()["q_gt"]
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    assert tilt.max() < 15.0
    m = compute_metrics(r)
    assert m["hover"]["rmse_cm"]["xyz"] < 12.0
