"""One world per env, and a cheap reset of the vehicle into a hovering state in the air.

Building the :class:`~nanoflie.sim.world.World` (MJCF, textures, compile) is the slow part, so
:class:`VehicleFactory` does it once. Each episode then resets ``MjData``, applies the drawn
domain randomisation to the model in place (mass, motor lag) and to the vehicle options
(thrust scale, battery charge), and builds a fresh :class:`SimCrazyflie` on the same world
(its constructor only reads the model and sets actuator gears).

The vehicle starts as if it had calibrated on the ground, taken off and been hovering:
the gyro bias is known, the onboard attitude equals the true one, the thrust lock is released,
the rotors spin at hover thrust and the commander holds a hover setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from nanoflie.core.constants import DEG_PER_RAD, GRAVITY_M_S2
from nanoflie.core.geometry.rotation import quat_from_rpy
from nanoflie.core.messages import Setpoint
from nanoflie.core.rng import RandomStreams
from nanoflie.envs.options import EnvOptions, RandomizationOptions, StartOptions
from nanoflie.flight.assemble import build_world
from nanoflie.sim.crazyflie import SimCrazyflie
from nanoflie.sim.power import pwm_for_thrust, resolve_motors


@dataclass(frozen=True, slots=True)
class StartState:
    p_BinW: tuple[float, float, float]
    q_WtoB_wxyz: tuple[float, float, float, float]
    v_BinW: tuple[float, float, float]
    omega_B: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class EpisodeParams:
    """One draw of the domain randomisation."""

    mass_scale: float
    thrust_scale: float
    motor_time_constant_s: float
    mocap_lag_s: float
    mocap_noise_m: float
    battery_soc: float


def sample_start(
    rng: np.random.Generator, centre: tuple[float, float, float], yaw: float, opts: StartOptions
) -> StartState:
    """A hovering start drawn uniformly in the box and angle ranges of ``opts``."""
    u = rng.uniform(-1.0, 1.0, size=12).tolist()
    b = opts.box_half_m
    p = (centre[0] + b[0] * u[0], centre[1] + b[1] * u[1], centre[2] + b[2] * u[2])
    tilt = math.radians(opts.max_tilt_deg)
    q = quat_from_rpy(tilt * u[3], tilt * u[4], yaw + math.radians(opts.max_yaw_deg) * u[5])
    s = opts.max_speed_m_s
    w = math.radians(opts.max_rate_deg_s)
    return StartState(p, q, (s * u[6], s * u[7], s * u[8]), (w * u[9], w * u[10], w * u[11]))


def sample_params(
    rng: np.random.Generator, r: RandomizationOptions, options: EnvOptions
) -> EpisodeParams:
    """Uniform draws in each range (one draw per range, always, so streams stay aligned)."""

    def fixed(value: float) -> tuple[float, float]:
        return (value, value)

    vo, mo = options.vehicle, options.mocap
    ranges = (
        r.mass_scale,
        r.thrust_scale,
        r.motor_time_constant_s or fixed(vo.motors.time_constant_s),
        r.mocap_lag_s or fixed(mo.lag_s),
        r.mocap_noise_m or fixed(mo.noise_std_m),
        r.battery_soc or fixed(vo.battery.initial_soc),
    )
    for name, (lo, hi) in zip(EpisodeParams.__slots__, ranges, strict=True):
        if hi < lo:
            raise ValueError(f"randomization.{name}: the range ({lo}, {hi}) has hi < lo")
    u = rng.random(len(ranges)).tolist()
    return EpisodeParams(*(lo + (hi - lo) * x for (lo, hi), x in zip(ranges, u, strict=True)))


def spawn_streams(rng: np.random.Generator) -> RandomStreams:
    """Independent generators for the vehicle's noise sources, seeded from ``rng``."""
    return RandomStreams.from_generator(rng)


class VehicleFactory:
    """Owns the world; :meth:`reset` returns a hovering vehicle in the air."""

    def __init__(self, options: EnvOptions):
        self.options = options
        vo = options.vehicle
        wo = options.world
        self.world = build_world(vo, wo)
        m = self.world.model
        root = self.world.vehicle_body
        self._bodies = [b for b in range(m.nbody) if b != 0 and int(m.body_rootid[b]) == root]
        self._mass0 = m.body_mass[self._bodies].copy()
        self._inertia0 = m.body_inertia[self._bodies].copy()
        self._subtree0 = m.body_subtreemass.copy()
        self._vehicle_mass0 = self.world.vehicle_mass
        self._thrust_ids = list(self.world.thrust_actuators)
        self.lag = vo.motors.lag

    def reset(
        self, start: StartState, params: EpisodeParams, streams: RandomStreams
    ) -> tuple[SimCrazyflie, float]:
        """A vehicle at ``start``; returns it and its hover PWM per motor."""
        w = self.world
        m, d = w.model, w.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)  # the contact gate reads the room's geometry poses from ``d``
        s = params.mass_scale
        m.body_mass[self._bodies] = self._mass0 * s
        m.body_inertia[self._bodies] = self._inertia0 * s
        m.body_subtreemass[:] = self._subtree0
        m.body_subtreemass[self._bodies] = self._subtree0[self._bodies] * s
        m.body_subtreemass[0] = self._subtree0[0] + (s - 1.0) * self._vehicle_mass0
        w.vehicle_mass = self._vehicle_mass0 * s
        if self.lag:
            m.actuator_dynprm[self._thrust_ids, 0] = params.motor_time_constant_s
        vo = self.options.vehicle
        motors = resolve_motors(vo.motors, vo.model)  # the model's own thrust curve, then scaled
        vo = replace(
            vo,
            motors=replace(motors, thrust_scale=motors.thrust_scale * params.thrust_scale),
            battery=replace(vo.battery, initial_soc=params.battery_soc),
        )
        veh = SimCrazyflie(w, vo, streams)
        veh.set_state(start.p_BinW, start.q_WtoB_wxyz, start.v_BinW, start.omega_B)
        hover_n = w.vehicle_mass * GRAVITY_M_S2 / 4.0
        veh.set_rotor_thrust(hover_n)
        veh.calibrator.bias = tuple(b * DEG_PER_RAD for b in veh.imu.gyro_bias)
        veh.fusion.reset(start.q_WtoB_wxyz)
        veh.euler = veh.fusion.euler_rpy_deg()
        veh.controller.reset(veh.euler[2])
        for _ in range(3):  # the loaded voltage at hover (no time passes: the charge is kept)
            veh.battery.update([hover_n] * 4, 0.0)
        gain = sum(veh.motor_gain) / 4.0
        hover_pwm = pwm_for_thrust(hover_n / gain, veh.battery.vbat, vo.motors)
        return veh, hover_pwm


def prime_commander(veh: SimCrazyflie, hover_pwm: float) -> None:
    """Release the thrust lock and hold a level hover setpoint, as if streaming before t = 0."""
    thrust = hover_pwm
    if veh.profile.battery_compensation:
        thrust = hover_pwm * veh.battery.vbat / 4.2
    veh.commander.receive(Setpoint(0.0, 0.0, 0.0, 0.0, 0), 0.0)
    veh.commander.receive(Setpoint(0.0, 0.0, 0.0, 0.0, int(thrust)), 0.0)
