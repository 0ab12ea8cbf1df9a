"""A simulated Crazyflie: the MuJoCo body, its motors and battery, and the onboard firmware.

:class:`SimCrazyflie` implements the :class:`~nanoflie.ports.Vehicle` port. Setpoints travel
over a :class:`~nanoflie.sim.link.DelayLine` (the radio) into the firmware's commander; the
firmware samples the IMU, runs the Mahony fusion, the attitude and rate PIDs and the mixer at
the rates of its profile; the motors follow their PWM with a first-order lag, scaled by the
battery voltage, the ground effect and a per-motor imbalance. Telemetry comes back over the
radio at the configured rates.

The inner loop is written with plain floats: it runs at 500 Hz and has to stay far above real
time (``nanoflie bench physics``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from time import perf_counter as _perf_counter
from typing import Literal

import mujoco
import numpy as np
from nanoflie.control.commander import Commander, CommanderOptions
from nanoflie.control.firmware import AttitudeRateController, get_profile
from nanoflie.estimation.mahony import (
    GyroBiasCalibrator,
    GyroBiasOptions,
    MahonyFilter,
    MahonyOptions,
)
from nanoflie.sim.aero import AeroOptions, Disturbance, DisturbanceOptions, ground_effect_gain
from nanoflie.sim.link import DelayLine, LinkOptions
from nanoflie.sim.power import Battery, BatteryOptions, MotorOptions
from nanoflie.sim.sensors.baro import BaroOptions, vehicle_barometer
from nanoflie.sim.sensors.imu import ImuNoise, ImuOptions
from nanoflie.sim.world import ContactGate, World

from nanoflie.config import bounded
from nanoflie.messages import Attitude, Baro, ImuSample, MotorOutput, Setpoint
from nanoflie.messages import Battery as BatteryMsg

G = 9.80665
RAD = 180.0 / math.pi
# M1 and M3 spin CCW (reaction torque CW, -z); M2 and M4 spin CW.
YAW_SIGN = (-1.0, 1.0, -1.0, 1.0)


@dataclass(frozen=True)
class TelemetryOptions:
    attitude_hz: float = bounded(100.0, 0.0, 500.0)
    imu_hz: float = bounded(100.0, 0.0, 500.0)
    baro_hz: float = bounded(0.0, 0.0, 100.0, "0 until the barometer model is enabled")
    battery_hz: float = bounded(10.0, 0.0, 100.0)


@dataclass(frozen=True)
class VehicleOptions:
    model: Literal["crazyflie1_camera", "crazyflie21"] = "crazyflie1_camera"
    firmware: Literal["cf1_2014", "cf2"] = "cf1_2014"
    camera_powered: bool = True
    regulator: bool = True
    payload: bool = True  # crazyflie1_camera only: False flies the bare 18.46 g Crazyflie
    motors: MotorOptions = field(default_factory=MotorOptions)
    battery: BatteryOptions = field(default_factory=BatteryOptions)
    aero: AeroOptions = field(default_factory=AeroOptions)
    disturbance: DisturbanceOptions = field(default_factory=DisturbanceOptions)
    imu: ImuOptions = field(default_factory=ImuOptions)
    baro: BaroOptions = field(default_factory=BaroOptions)
    commander: CommanderOptions = field(default_factory=CommanderOptions)
    gyro_bias: GyroBiasOptions = field(default_factory=GyroBiasOptions)
    telemetry: TelemetryOptions = field(default_factory=TelemetryOptions)
    link: LinkOptions = field(default_factory=LinkOptions)


@dataclass(frozen=True, slots=True)
class TruthState:
    t: float
    p_BinW: np.ndarray
    q_WtoB_wxyz: np.ndarray
    v_BinW: np.ndarray
    omega_B: np.ndarray


class SimCrazyflie:
    """The simulated vehicle; advance it with :meth:`step_until`."""

    def __init__(
        self,
        world: World,
        options: VehicleOptions,
        rngs: dict[str, np.random.Generator],
    ):
        self.world = world
        self.options = options
        m, d = world.model, world.data
        self.model, self.data = m, d
        self.dt = float(m.opt.timestep)
        self.t = 0.0
        self._step = 0
        profile = get_profile(options.firmware)
        self.profile = profile
        rate_div = round(1.0 / (profile.rate_hz * self.dt))
        if rate_div < 1 or abs(rate_div * self.dt * profile.rate_hz - 1.0) > 1e-6:
            raise ValueError(
                f"physics timestep {self.dt} s does not divide the rate loop of {profile.name}"
            )
        self._rate_div = rate_div
        self._att_div = round(profile.rate_hz / profile.attitude_hz) * rate_div
        self._fus_div = round(profile.rate_hz / profile.fusion_hz) * rate_div
        self._aero_div = max(1, round(0.01 / self.dt))  # aero, battery, telemetry at 100 Hz
        self.controller = AttitudeRateController(profile)
        self.commander = Commander(options.commander)
        self.fusion = MahonyFilter(MahonyOptions(profile.mahony_two_kp, profile.mahony_two_ki))
        self.calibrator = GyroBiasCalibrator(options.gyro_bias)
        self.imu = ImuNoise(options.imu, rngs["imu"], profile.rate_hz)
        self.battery = Battery(options.battery, options.camera_powered)
        self.disturbance = Disturbance(
            options.disturbance, rngs["disturbance"], self.dt * self._aero_div
        )
        self.uplink: DelayLine[Setpoint] = DelayLine(options.link, rngs["uplink"])
        self.downlink: DelayLine[object] = DelayLine(options.link, rngs["downlink"])
        mo = options.motors
        if mo.imbalance:
            gains = 1.0 + mo.imbalance_std * rngs["vehicle"].standard_normal(4)
            self.motor_gain = [float(g) for g in gains]
        else:
            self.motor_gain = [1.0, 1.0, 1.0, 1.0]
        self.mass = world.vehicle_mass
        for i, aid in enumerate(world.thrust_actuators):
            m.actuator_gear[aid, 5] = YAW_SIGN[i] * mo.torque_per_thrust_m
        ids = list(world.thrust_actuators)
        if ids != list(range(ids[0], ids[0] + 4)):
            raise RuntimeError("thrust actuators must be consecutive")
        self._ctrl_slice = slice(ids[0], ids[0] + 4)
        self._act_slice = (
            slice(int(m.actuator_actadr[ids[0]]), int(m.actuator_actadr[ids[0]]) + 4)
            if m.na
            else None
        )
        self.rotor_thrust = [0.0, 0.0, 0.0, 0.0]
        self._thrust_poly = tuple(float(c) for c in mo.thrust_poly)
        self._thrust_scale = float(mo.thrust_scale)
        self.pwm = (0, 0, 0, 0)
        self._gyro_adr = world.gyro_adr
        self._acc_adr = world.acc_adr
        self._body = world.vehicle_body
        self._force_body = world.vehicle_force_body
        self._rotor_arm_m = world.rotor_arm_m
        self._qadr = world.qpos_adr
        self._vadr = world.qvel_adr
        self.gyro_deg = [0.0, 0.0, 0.0]
        self.acc_g = [0.0, 0.0, 1.0]
        self.euler = (0.0, 0.0, 0.0)
        self.thrust_cmd = 0.0
        self._telemetry_due = {}
        tel = options.telemetry
        for name, hz in (
            ("attitude", tel.attitude_hz),
            ("imu", tel.imu_hz),
            ("baro", tel.baro_hz),
            ("battery", tel.battery_hz),
        ):
            if hz > 0:
                self._telemetry_due[name] = (0.0, 1.0 / hz)
        self.downlink_bytes_s = self._downlink_load()
        self.downlink.set_downlink_load(self.downlink_bytes_s)
        self.uplink.set_downlink_load(self.downlink_bytes_s)
        self.max_contact_speed = 0.0
        self.step_wall_s = 0.0  # wall time spent in step_until (physics and firmware)
        self._contact_gate = ContactGate(world) if world.options.contact_gate else None
        self.baro_source = vehicle_barometer(options.baro, rngs["baro"], self)
        mujoco.mj_forward(m, d)

    # -- the Vehicle port ---------------------------------------------------------------
    def send_setpoint(self, setpoint: Setpoint) -> None:
        self.uplink.push(self.t, setpoint)

    def telemetry(self) -> Iterable[object]:
        return self.downlink.pop_ready(self.t)

    # -- ground truth -------------------------------------------------------------------
    def truth(self) -> TruthState:
        d = self.data
        qa, va = self._qadr, self._vadr
        return TruthState(
            t=self.t,
            p_BinW=d.qpos[qa : qa + 3].copy(),
            q_WtoB_wxyz=d.qpos[qa + 3 : qa + 7].copy(),
            v_BinW=d.qvel[va : va + 3].copy(),
            omega_B=d.qvel[va + 3 : va + 6].copy(),
        )

    @property
    def thrust_fraction(self) -> float:
        """Mean PWM over 65535: the 'throttle' of thesis fig. 7.2."""
        return sum(self.pwm) / (4 * 65535.0)

    def set_gains(self, **changes) -> None:
        self.controller.set_gains(**changes)

    # -- stepping -------------------------------------------------------------------------
    def step_until(self, t_end: float) -> None:
        """Advance physics and firmware to ``t_end`` (in whole physics steps)."""
        w0 = _perf_counter()
        n = int(round((t_end - self.t) / self.dt))
        m, d = self.model, self.data
        step = mujoco.mj_step
        uplink_q = self.uplink._q
        rate_div, aero_div = self._rate_div, self._aero_div
        k = self._step
        dt = self.dt
        for _ in range(n):
            t = k * dt
            if uplink_q and uplink_q[0][0] <= t:
                for sp in self.uplink.pop_ready(t):
                    self.commander.receive(sp, t)
            if k % rate_div == 0:
                self._firmware_tick(k, t)
            if k % aero_div == 0:
                self._aero_tick(t)
            step(m, d)
            k += 1
        self._step = k
        self.t = k * dt
        self.step_wall_s += _perf_counter() - w0

    def _set_motors(self, pwm: tuple[int, int, int, int]) -> None:
        """Commanded rotor thrusts; the lag is the actuators' filterexact dynamics."""
        self.pwm = pwm
        c0, c1, c2, c3 = self._thrust_poly
        k = self.battery.vbat * (1.0 / 65535.0)
        scale = self._thrust_scale * self._ground_gain
        g0, g1, g2, g3 = self.motor_gain
        p0, p1, p2, p3 = pwm
        v = k * p0
        f0 = (c0 + v * (c1 + v * (c2 + v * c3))) * scale * g0 if p0 > 0 else 0.0
        v = k * p1
        f1 = (c0 + v * (c1 + v * (c2 + v * c3))) * scale * g1 if p1 > 0 else 0.0
        v = k * p2
        f2 = (c0 + v * (c1 + v * (c2 + v * c3))) * scale * g2 if p2 > 0 else 0.0
        v = k * p3
        f3 = (c0 + v * (c1 + v * (c2 + v * c3))) * scale * g3 if p3 > 0 else 0.0
        self.data.ctrl[self._ctrl_slice] = (
            f0 if f0 > 0.0 else 0.0,
            f1 if f1 > 0.0 else 0.0,
            f2 if f2 > 0.0 else 0.0,
            f3 if f3 > 0.0 else 0.0,
        )

    _ground_gain = 1.0

    def _firmware_tick(self, k: int, t: float) -> None:
        sd = self.data.sensordata.tolist()
        ga, aa = self._gyro_adr, self._acc_adr
        gx, gy, gz, ax, ay, az = self.imu.apply6(
            sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], self._thrust_ratio
        )
        gx, gy, gz = gx * RAD, gy * RAD, gz * RAD
        ax, ay, az = ax * _INV_G, ay * _INV_G, az * _INV_G
        cal = self.calibrator
        if not cal.calibrated:
            cal.add(gx, gy, gz)
            self.gyro_deg = [gx, gy, gz]
            self.acc_g = [ax, ay, az]
            self._set_motors((0, 0, 0, 0))
            return
        bx, by, bz = cal.bias
        gx -= bx
        gy -= by
        gz -= bz
        self.gyro_deg = [gx, gy, gz]
        self.acc_g = [ax, ay, az]
        prof = self.profile
        if k % self._fus_div == 0:
            self.fusion.update(gx, gy, gz, ax, ay, az, 1.0 / prof.fusion_hz)
            self.euler = self.fusion.euler_rpy_deg()
        ctl = self.controller
        if k % self._att_div == 0:
            cmd = self.commander.command(t)
            self.thrust_cmd = cmd.thrust
            roll, pitch, yaw = self.euler
            if cmd.thrust <= 0.0:
                ctl.reset(yaw)
            else:
                ctl.attitude_update(cmd, roll, pitch, yaw)
        thrust = self.thrust_cmd
        if thrust <= 0.0:
            self._set_motors(_OFF)
            return
        if prof.battery_compensation:
            thrust = _compensate(thrust, self.battery.vbat)
        if type(ctl) is AttitudeRateController:  # the fused hot path (same arithmetic)
            self._set_motors(ctl.rate_update_mix(gx, gy, gz, thrust))
        else:  # a wrapped controller (the gymnasium action levels)
            ctl.rate_update(gx, gy, gz)
            self._set_motors(ctl.mix(thrust))

    _thrust_ratio = 0.0

    def _aero_tick(self, t: float) -> None:
        d = self.data
        if self._act_slice is not None:
            self.rotor_thrust = d.act[self._act_slice].tolist()
        else:
            self.rotor_thrust = d.ctrl[self._ctrl_slice].tolist()
        self._thrust_ratio = sum(self.rotor_thrust) / (self.mass * G)
        qa, va = self._qadr, self._vadr
        dist = self.disturbance
        dist.step()
        wx, wy, wz = dist.wind_velocity()
        vx, vy, vz = d.qvel[va], d.qvel[va + 1], d.qvel[va + 2]
        rx, ry, rz = vx - wx, vy - wy, vz - wz  # air-relative velocity, world frame
        R = d.xmat[self._body]
        # world -> body: v_B = R^T v_W
        bx = R[0] * rx + R[3] * ry + R[6] * rz
        by = R[1] * rx + R[4] * ry + R[7] * rz
        bz = R[2] * rx + R[5] * ry + R[8] * rz
        ao = self.options.aero
        fx = fy = fz = 0.0
        if ao.rotor_drag:
            mo = self.options.motors
            omega_sum = 0.0
            for p in self.pwm:
                if p > 0:
                    omega_sum += mo.omega_per_pwm * p + mo.omega_offset
            fx = -ao.drag_k_xy * omega_sum * bx
            fy = -ao.drag_k_xy * omega_sum * by
            fz = -ao.drag_k_z * omega_sum * bz
        # back to world, plus linear airframe drag against the air-relative velocity
        c = (
            self.options.disturbance.body_drag_n_per_m_s
            if self.options.disturbance.enabled
            else 0.0
        )
        xf = d.xfrc_applied[self._force_body]
        xf[0] = R[0] * fx + R[1] * fy + R[2] * fz - c * rx
        xf[1] = R[3] * fx + R[4] * fy + R[5] * fz - c * ry
        xf[2] = R[6] * fx + R[7] * fy + R[8] * fz - c * rz
        # Rotor drag acts in the rotor plane, h above the centre of mass: tau_B = (0, 0, h) x f_B.
        h = self._rotor_arm_m
        tx, ty, tz = dist.torque
        tx -= h * fy
        ty += h * fx
        xf[3] = R[0] * tx + R[1] * ty + R[2] * tz
        xf[4] = R[3] * tx + R[4] * ty + R[5] * tz
        xf[5] = R[6] * tx + R[7] * ty + R[8] * tz
        z = d.qpos[qa + 2] - self.world.rotor_height_offset
        self._ground_gain = ground_effect_gain(z, ao)
        self.battery.update(self.rotor_thrust, self.dt * self._aero_div)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if self._contact_gate is not None:
            self._contact_gate.update(t, d.qpos[qa : qa + 3], speed, self.dt * self._aero_div)
        if d.ncon > 0 and speed > self.max_contact_speed and t > 0.5:
            self.max_contact_speed = speed
        self._telemetry(t)

    def _downlink_load(self) -> float:
        """Bytes per second the configured telemetry puts on the radio."""
        sizes = {"attitude": 4 + 12, "imu": 4 + 24, "baro": 4 + 12, "battery": 4 + 6}
        total = 0.0
        for name, (_, period) in self._telemetry_due.items():
            total += (sizes[name] + self.options.link.packet_overhead_b) / period
        return total

    def _telemetry(self, t: float) -> None:
        due = self._telemetry_due
        for name, (t_next, period) in due.items():
            if t < t_next:
                continue
            due[name] = (t_next + period, period)
            msg = self._make_telemetry(name, t)
            if msg is not None:
                self.downlink.push(t, msg)

    def _make_telemetry(self, name: str, t: float) -> object | None:
        if name == "attitude":
            r, p, y = self.euler
            f = self.fusion
            return Attitude(t, np.array(f.q_wxyz), r, p, y)
        if name == "imu":
            g = self.gyro_deg
            a = self.acc_g
            return ImuSample(
                t,
                np.array([g[0], g[1], g[2]]) / RAD,
                np.array([a[0], a[1], a[2]]) * G,
            )
        if name == "battery":
            b = self.battery
            return BatteryMsg(t, b.vbat, b.soc, b.current_a)
        if name == "baro" and self.baro_source is not None:
            sample = self.baro_source(t)
            return sample if isinstance(sample, Baro) else None
        return None

    def motor_output(self) -> MotorOutput:
        return MotorOutput(self.t, self.pwm)


_OFF = (0, 0, 0, 0)
_INV_G = 1.0 / G


def _compensate(thrust: float, vbat: float) -> float:
    """Current firmware's battery compensation: scale PWM so thrust is voltage-independent."""
    if vbat <= 2.0:
        return thrust
    return min(65535.0, thrust * 4.2 / vbat)
