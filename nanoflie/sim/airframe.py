"""The airframe of the simulated Crazyflie: its MuJoCo body, motors, battery and aerodynamics.

:class:`Airframe` owns what is physical: the free body and its four thrust actuators (the
motor lag is the actuators' own first-order dynamics), the per-motor imbalance, the battery,
the rotor drag, the airframe drag and the disturbances, the ground effect and the contact
gate. Its state array is shared with the onboard firmware (layout ``V_*`` of
:mod:`nanoflie.sim.onboard_tick`): the firmware's motor PWMs come in through it, and the
battery voltage, the ground-effect thrust scale and the thrust ratio go out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.messages import Battery as BatteryMsg
from nanoflie.core.rng import RandomStreams
from nanoflie.models.specs import MOTOR_SPIN
from nanoflie.sim.aero import Disturbance, ground_effect_gain
from nanoflie.sim.onboard_tick import V_PWM, V_RATIO, V_SCALE, V_VBAT, new_shared_state
from nanoflie.sim.power import Battery, resolve_motors
from nanoflie.sim.world import ContactGate, World

if TYPE_CHECKING:
    from nanoflie.sim.options import VehicleOptions

# M1 and M3 spin CCW (reaction torque CW, -z); M2 and M4 spin CW. The model's thrust actuators
# carry the same yaw gear (nanoflie.models.specs.yaw_gear); it is set again here from the options.
YAW_SIGN = tuple(-float(s) for s in MOTOR_SPIN)
AERO_PERIOD_S = 0.01  # aero, battery and telemetry run at 100 Hz


@dataclass(frozen=True, slots=True)
class TruthState:
    """The vehicle's true state at time ``t`` (W: world, B: body; x fwd, y left, z up)."""

    t: float
    p_BinW: np.ndarray
    q_WtoB_wxyz: np.ndarray
    v_BinW: np.ndarray
    omega_B: np.ndarray


class Airframe:
    """The body in ``world``, its motors, battery and aerodynamics; :meth:`aero_tick` at 100 Hz."""

    def __init__(self, world: World, options: VehicleOptions, rngs: RandomStreams):
        self.world = world
        self.options = options
        m, d = world.model, world.data
        self.model, self.data = m, d
        self.dt = float(m.opt.timestep)
        self.aero_div = max(1, round(AERO_PERIOD_S / self.dt))  # physics steps per aero tick
        self._aero_dt = self.dt * self.aero_div
        self.battery = Battery(options.battery, options.camera_powered)
        self.disturbance = Disturbance(options.disturbance, rngs.disturbance, self._aero_dt)
        mo = resolve_motors(options.motors, options.model)  # the vehicle's own thrust curve
        if mo.imbalance:
            gains = 1.0 + mo.imbalance_std * rngs.vehicle.standard_normal(4)
            self.motor_gain = [float(g) for g in gains]
        else:
            self.motor_gain = [1.0, 1.0, 1.0, 1.0]
        # mass, (the firmware's mode flags), thrust scale, max contact speed, contact gate (2):
        # the layout H_* of nanoflie.sim.airframe_kernels, which a compiled loop steps in place
        self.h = np.zeros(6)
        self.rt = np.zeros(4)  # the rotor thrusts at the last 100 Hz tick, N
        self.mass = world.vehicle_mass
        self._set_up_actuators(mo.torque_per_thrust_m)
        self._thrust_scale = float(mo.thrust_scale)
        self.state = new_shared_state(
            mo.thrust_poly, self.motor_gain, self._thrust_scale, self.battery.vbat
        )
        self.gyro_adr, self.acc_adr = world.gyro_adr, world.acc_adr
        self._body = world.vehicle_body
        self._force_body = world.vehicle_force_body
        self._rotor_arm_m = world.rotor_arm_m
        self._qa, self._va = world.qpos_adr, world.qvel_adr
        ao = options.aero
        self._drag = (
            ao.drag_k_xy if ao.rotor_drag else None,
            ao.drag_k_z,
            mo.omega_per_pwm,
            mo.omega_offset,
            options.disturbance.body_drag_n_per_m_s if options.disturbance.enabled else 0.0,
        )
        self.max_contact_speed = 0.0
        gate_state = self.h[4:6]
        self._contact_gate = (
            ContactGate(world, state=gate_state) if world.options.contact_gate else None
        )

    mass = property(lambda self: float(self.h[0]), lambda self, x: self.h.__setitem__(0, x))
    _thrust_scale = property(
        lambda self: float(self.h[2]), lambda self, x: self.h.__setitem__(2, x)
    )
    max_contact_speed = property(
        lambda self: float(self.h[3]), lambda self, x: self.h.__setitem__(3, x)
    )

    @property
    def rotor_thrust(self) -> list[float]:
        """The four rotor thrusts at the last 100 Hz tick, N."""
        return self.rt.tolist()

    @rotor_thrust.setter
    def rotor_thrust(self, thrust_n: Sequence[float]) -> None:
        self.rt[:] = thrust_n

    def _set_up_actuators(self, torque_per_thrust_m: float) -> None:
        m = self.model
        for i, aid in enumerate(self.world.thrust_actuators):
            m.actuator_gear[aid, 5] = YAW_SIGN[i] * torque_per_thrust_m
        ids = list(self.world.thrust_actuators)
        if ids != list(range(ids[0], ids[0] + 4)):
            raise RuntimeError("thrust actuators must be consecutive")
        self.ctrl_start = ids[0]  # d.ctrl[ctrl_start : ctrl_start + 4]: commanded thrusts, N
        self._ctrl_slice = slice(ids[0], ids[0] + 4)
        adr = int(m.actuator_actadr[ids[0]])
        self._act_slice = slice(adr, adr + 4) if m.na else None

    # -- state ----------------------------------------------------------------------------
    def truth(self, t: float) -> TruthState:
        d = self.data
        qa, va = self._qa, self._va
        return TruthState(
            t=t,
            p_BinW=d.qpos[qa : qa + 3].copy(),
            q_WtoB_wxyz=d.qpos[qa + 3 : qa + 7].copy(),
            v_BinW=d.qvel[va : va + 3].copy(),
            omega_B=d.qvel[va + 3 : va + 6].copy(),
        )

    def truth_pose(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t, p_BinW, q_WtoB_wxyz)``, copies: the pose a motion-capture system sees."""
        qpos, qa = self.data.qpos, self._qa
        return t, qpos[qa : qa + 3].copy(), qpos[qa + 3 : qa + 7].copy()

    def set_state(
        self,
        p_BinW: Sequence[float] | None = None,
        q_WtoB_wxyz: Sequence[float] | None = None,
        v_BinW: Sequence[float] | None = None,
        omega_B: Sequence[float] | None = None,
    ) -> None:
        """Place the body (the parts given; the rest stay) and recompute MuJoCo's derived state."""
        d = self.data
        qa, va = self._qa, self._va
        if p_BinW is not None:
            d.qpos[qa : qa + 3] = p_BinW
        if q_WtoB_wxyz is not None:
            d.qpos[qa + 3 : qa + 7] = q_WtoB_wxyz
        if v_BinW is not None:
            d.qvel[va : va + 3] = v_BinW
        if omega_B is not None:
            d.qvel[va + 3 : va + 6] = omega_B
        mujoco.mj_forward(self.model, d)

    def set_rotor_thrust(self, thrust_n: float | Sequence[float]) -> None:
        """The rotors produce ``thrust_n`` (N, one value or four) now: lag state and command."""
        d = self.data
        if self._act_slice is not None:
            d.act[self._act_slice] = thrust_n
        d.ctrl[self._ctrl_slice] = thrust_n

    def battery_message(self, t: float) -> BatteryMsg:
        b = self.battery
        return BatteryMsg(t, b.vbat, b.soc, b.current_a)

    def sync_battery(self) -> None:
        """The battery's voltage into the shared state (after the battery was changed directly)."""
        self.state[V_VBAT] = self.battery.vbat

    # -- the 100 Hz tick --------------------------------------------------------------------
    def aero_tick(self, t: float) -> None:
        """Rotor thrust, disturbance and drag forces, ground effect, battery, contact check."""
        d = self.data
        src = d.act[self._act_slice] if self._act_slice is not None else d.ctrl[self._ctrl_slice]
        rotor_thrust = src.tolist()
        self.rt[:] = src
        v = self.state
        v[V_RATIO] = sum(rotor_thrust) / (self.mass * GRAVITY_M_S2)
        qa, va = self._qa, self._va
        dist = self.disturbance
        dist.step()
        wx, wy, wz = dist.wind_velocity()
        vx, vy, vz = d.qvel[va : va + 3].tolist()
        self._apply_drag(vx - wx, vy - wy, vz - wz)  # air-relative velocity, world frame
        z = float(d.qpos[qa + 2]) - self.world.rotor_height_offset
        v[V_SCALE] = self._thrust_scale * ground_effect_gain(z, self.options.aero)
        v[V_VBAT] = self.battery.update(rotor_thrust, self._aero_dt)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if self._contact_gate is not None:
            self._contact_gate.update(t, d.qpos[qa : qa + 3], speed, self._aero_dt)
        if d.ncon > 0 and speed > self.max_contact_speed and t > 0.5:
            self.max_contact_speed = speed

    def _apply_drag(self, rx: float, ry: float, rz: float) -> None:
        """Rotor drag, airframe drag and the disturbance torque for air velocity ``r`` (W)."""
        R = self.data.xmat[self._body].tolist()
        # world -> body: v_B = R^T v_W
        bx = R[0] * rx + R[3] * ry + R[6] * rz
        by = R[1] * rx + R[4] * ry + R[7] * rz
        bz = R[2] * rx + R[5] * ry + R[8] * rz
        fx = fy = fz = 0.0
        drag_xy, drag_z, omega_per_pwm, omega_offset, c = self._drag
        if drag_xy is not None:
            v = self.state
            omega_sum = 0.0
            for i in range(4):
                p = int(v[V_PWM + i])
                if p > 0:
                    omega_sum += omega_per_pwm * p + omega_offset
            fx = -drag_xy * omega_sum * bx
            fy = -drag_xy * omega_sum * by
            fz = -drag_z * omega_sum * bz
        # Rotor drag acts in the rotor plane, h above the centre of mass: tau_B = (0, 0, h) x f_B.
        h = self._rotor_arm_m
        tx, ty, tz = self.disturbance.torque
        tx -= h * fy
        ty += h * fx
        # Back to world, plus linear airframe drag against the air-relative velocity.
        self.data.xfrc_applied[self._force_body] = (
            R[0] * fx + R[1] * fy + R[2] * fz - c * rx,
            R[3] * fx + R[4] * fy + R[5] * fz - c * ry,
            R[6] * fx + R[7] * fy + R[8] * fz - c * rz,
            R[0] * tx + R[1] * ty + R[2] * tz,
            R[3] * tx + R[4] * ty + R[5] * tz,
            R[6] * tx + R[7] * ty + R[8] * tz,
        )
