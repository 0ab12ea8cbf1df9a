"""The inter-vehicle downwash (nanoflie.sim.downwash) and the shared stepping of a swarm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nanoflie.core.messages import PoseEstimate, Setpoint
from nanoflie.sim.downwash import (
    AIR_DENSITY_KG_M3,
    DownwashOptions,
    disk_force,
    jet_sigma0,
    jet_velocity,
)

pytestmark = pytest.mark.unit

R = 0.0234  # the crazyflie21 propeller radius
T = 0.284  # its hover thrust (29 g), N


@pytest.mark.parametrize("depth", [0.01, 0.3, 1.0, 2.5])
def test_the_jet_carries_the_thrust_as_momentum_flux_at_every_depth(depth):
    r = np.linspace(0.0, 2.0, 20001)
    u = jet_velocity(T, depth, r, jet_sigma0(R))
    flux = np.trapezoid(AIR_DENSITY_KG_M3 * u * u * 2.0 * math.pi * r, r)
    assert flux == pytest.approx(T, rel=1e-3)


def test_the_jet_starts_as_the_momentum_theory_wake_and_decays_below():
    v_h = math.sqrt(T / (2.0 * AIR_DENSITY_KG_M3 * 4 * math.pi * R * R))
    assert jet_velocity(T, 1e-9, 0.0, jet_sigma0(R)) == pytest.approx(2.0 * v_h, rel=1e-6)
    u = jet_velocity(T, np.array([0.1, 0.3, 1.0, 3.0]), 0.0, jet_sigma0(R))
    assert np.all(np.diff(u) < 0.0)
    assert u[-1] < 0.25 * u[0]
    assert jet_velocity(T, -0.1, 0.0, jet_sigma0(R)) == 0.0  # above the rotors: nothing
    assert jet_velocity(0.0, 0.5, 0.0, jet_sigma0(R)) == 0.0
    s0 = jet_sigma0(R)
    assert jet_velocity(T, 0.5, 0.5, s0) < 1e-3 * jet_velocity(T, 0.5, 0.0, s0)  # narrow
    off = DownwashOptions(drag_coefficient=0.0)
    assert disk_force(3.0, R, off) == 0.0
    assert disk_force(3.0, R) == pytest.approx(0.5 * 1.204 * 1.17 * math.pi * R * R * 9.0)


APART = [(0.0, -0.25, 0.0), (0.0, 0.25, 0.0)]  # on the floor, calibrating at rest


def _swarm(starts, downwash=True, seed=0):
    from nanoflie.core.rng import RandomStreams
    from nanoflie.flight.assemble import build_swarm
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.downwash import Downwash
    from nanoflie.sim.swarm import SwarmStepper

    sc = load_scenario("serve_cf2")
    vs = build_swarm(sc, starts, [RandomStreams.spawn(seed + k) for k in range(len(starts))])
    dw = Downwash(vs, DownwashOptions(enabled=downwash))
    stepper = SwarmStepper(vs, dw)
    for v in vs:
        v.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
    stepper.step_until(0.6)  # gyro calibration at rest
    return sc, vs, stepper, dw


def _hover_pair(below: bool):
    """Two CF2s hovering on their own controllers, the second 0.4 m below the first (or 1 m
    beside it): the second's mean PWM and height error over the last second."""
    from nanoflie.core.messages import Goal
    from nanoflie.flight.sim import make_controller

    y1 = 0.0 if below else 1.0
    sc, vs, stepper, dw = _swarm(APART)
    goals = [np.array([0.0, 0.0, 1.5]), np.array([0.0, y1, 1.1])]
    ctls = [make_controller(sc) for _ in vs]
    for v, g in zip(vs, goals, strict=True):
        v.set_state(p_BinW=g)
        v.set_rotor_thrust(v.mass * 9.81 / 4.0)
    pwm, dz = [], []
    for k in range(200):  # 2 s at 100 Hz
        for v, c, g in zip(vs, ctls, goals, strict=True):
            t, p, q = v.truth_pose()
            sp = c.update(PoseEstimate(t, p, q, "truth"), Goal(g))
            v.send_setpoint(Setpoint(t, sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust))
        stepper.step_until(stepper.t + 0.01)
        if k >= 120:
            pwm.append(np.mean(vs[1].pwm))
            dz.append(float(vs[1].truth().p_BinW[2]) - goals[1][2])
    return float(np.mean(pwm)), float(np.mean(dz)), dw.force_n.copy()


def test_a_vehicle_under_another_needs_more_thrust():
    pwm_below, dz_below, force = _hover_pair(below=True)
    pwm_beside, dz_beside, force_beside = _hover_pair(below=False)
    assert force[1] > 0.1 * 0.284 and force[0] == 0.0  # the jet only blows down
    assert force_beside[1] < 1e-9
    assert pwm_below > 1.05 * pwm_beside  # it works harder to hold its height
    assert dz_below < dz_beside  # and sags under the jet while the integral catches up


def test_a_vehicle_under_another_sinks_on_the_same_motor_command():
    def sink(below: bool, downwash: bool = True) -> float:
        y1 = 0.0 if below else 1.0
        _, vs, stepper, _ = _swarm(APART, downwash)
        for v, p in zip(vs, ((0.0, 0.0, 1.5), (0.0, y1, 1.1)), strict=True):
            v.set_state(p_BinW=p)
            v.set_command_mode("motors")
            v.hold_motors([37000] * 4)
            v.set_rotor_thrust(v.mass * 9.81 / 4.0)
        stepper.step_until(stepper.t + 0.3)
        return float(vs[1].truth().p_BinW[2]) - 1.1

    beside = sink(False)
    assert sink(True) < beside - 0.02
    assert sink(True, downwash=False) == pytest.approx(beside, abs=2e-3)


def test_one_vehicle_on_the_swarm_stepper_flies_bit_for_bit_as_alone():
    from nanoflie.core.rng import RandomStreams
    from nanoflie.flight.assemble import build_swarm, build_vehicle, scenario_world
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.swarm import SwarmStepper

    sc = load_scenario("serve_cf2")
    alone = build_vehicle(sc, scenario_world(sc), RandomStreams.spawn(3))
    (swarmed,) = build_swarm(sc, [sc.world.start_p], [RandomStreams.spawn(3)])
    stepper = SwarmStepper([swarmed])
    for k in range(60):
        thrust = 0 if k < 5 else 42000
        for v, step in ((alone, alone.step_until), (swarmed, stepper.step_until)):
            v.send_setpoint(Setpoint(v.t, 2.0 * math.sin(k / 9.0), 1.0, 5.0, thrust))
            step(v.t + 0.02)
    assert np.array_equal(alone.data.qpos, swarmed.data.qpos)
    assert alone.pwm == swarmed.pwm and alone.t == swarmed.t
    assert float(alone.truth().p_BinW[2]) > 0.1  # it flew


def test_a_swarm_world_names_each_vehicle_by_its_prefix():
    _, vs, _, _ = _swarm([(0.0, -0.5, 0.0), (0.0, 0.5, 0.0)])
    assert [v.world.prefix for v in vs] == ["cf0/", "cf1/"]
    assert vs[0].data is vs[1].data
    assert vs[0].world.thrust_actuators != vs[1].world.thrust_actuators
    y = [float(v.truth().p_BinW[1]) for v in vs]
    assert y == pytest.approx([-0.5, 0.5], abs=1e-4)
