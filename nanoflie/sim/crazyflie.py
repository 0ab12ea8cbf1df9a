"""A simulated Crazyflie: the MuJoCo body, its motors and battery, and the onboard firmware.

:class:`SimCrazyflie` implements the :class:`~nanoflie.ports.Vehicle` port. Setpoints travel
over a :class:`~nanoflie.sim.link.DelayLine` (the radio) into the firmware's commander; the
firmware samples the IMU, runs the Mahony fusion, the attitude and rate PIDs and the mixer at
the rates of its profile; the motors follow their PWM with a first-order lag, scaled by the
battery voltage, the ground effect and a per-motor imbalance. Telemetry comes back over the
radio at the configured rates.

The 500 Hz tick runs as one compiled kernel (:func:`onboard_tick`, through ``nanoflie.jit``)
built from the same kernels the Python objects call, so it stays far above real time
(``nanoflie bench physics``); before the gyro calibration and with a wrapped controller (the
gymnasium action levels) the tick goes through the objects (``_firmware_tick_python``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from time import perf_counter as _perf_counter
from typing import Literal

import mujoco
import numpy as np

from nanoflie.config import bounded
from nanoflie.jit import njit
from nanoflie.messages import Attitude, Baro, ImuSample, MotorOutput, Setpoint
from nanoflie.messages import Battery as BatteryMsg
from nanoflie.rng import RandomStreams
from nanoflie.sim.aero import AeroOptions, Disturbance, DisturbanceOptions, ground_effect_gain
from nanoflie.sim.firmware.commander import Commander, CommanderOptions
from nanoflie.sim.firmware.mahony import (
    GyroBiasCalibrator,
    GyroBiasOptions,
    MahonyFilter,
    MahonyOptions,
    mahony_euler,
    mahony_kernel,
)
from nanoflie.sim.firmware.mixer import mix_kernel
from nanoflie.sim.firmware.stabilizer import (
    MODE_ON_ERROR,
    MODE_SHIFT,
    MODE_VBAT_COMP,
    MODE_YAW_RATE,
    AttitudeRateController,
    attitude_kernel,
    get_profile,
    rate_kernel,
)
from nanoflie.sim.link import DelayLine, LinkOptions
from nanoflie.sim.power import Battery, BatteryOptions, MotorOptions
from nanoflie.sim.sensors.baro import BaroOptions, vehicle_barometer
from nanoflie.sim.sensors.imu import ImuNoise, ImuOptions, imu_kernel
from nanoflie.sim.world import ContactGate, World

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
        rngs: RandomStreams,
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
        self.imu = ImuNoise(options.imu, rngs.imu, profile.rate_hz)
        self.battery = Battery(options.battery, options.camera_powered)
        self.disturbance = Disturbance(
            options.disturbance, rngs.disturbance, self.dt * self._aero_div
        )
        self.uplink: DelayLine[Setpoint] = DelayLine(options.link, rngs.uplink)
        self.downlink: DelayLine[object] = DelayLine(options.link, rngs.downlink)
        mo = options.motors
        if mo.imbalance:
            gains = 1.0 + mo.imbalance_std * rngs.vehicle.standard_normal(4)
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
        self._thrust_scale = float(mo.thrust_scale)
        # The onboard state the compiled firmware tick reads and writes (layout: _V_*).
        self._v = np.zeros(_V_SIZE)
        self._v[_V_ACC + 2] = 1.0
        self._v[_V_POLY : _V_POLY + 4] = mo.thrust_poly
        self._v[_V_MGAIN : _V_MGAIN + 4] = self.motor_gain
        self._v[_V_SCALE] = self._thrust_scale
        self._v[_V_VBAT] = self.battery.vbat
        self._fusion_dt = 1.0 / profile.fusion_hz
        self._att_dt = 1.0 / profile.attitude_hz
        self._rate_dt = 1.0 / profile.rate_hz
        self._bias_seen: tuple[float, float, float] | None = None
        self._gyro_adr = world.gyro_adr
        self._acc_adr = world.acc_adr
        self._body = world.vehicle_body
        self._force_body = world.vehicle_force_body
        self._rotor_arm_m = world.rotor_arm_m
        self._qadr = world.qpos_adr
        self._vadr = world.qvel_adr
        fo = self.fusion.options
        self._tick_args = (
            d.sensordata,
            self._gyro_adr,
            self._acc_adr,
            self.imu.p,
            self.fusion.s,
            fo.two_kp,
            fo.two_ki,
            self._fusion_dt,
            d.ctrl,
            self._ctrl_slice.start,
        )
        ao, mo = options.aero, options.motors
        self._drag = (
            ao.drag_k_xy if ao.rotor_drag else None,
            ao.drag_k_z,
            mo.omega_per_pwm,
            mo.omega_offset,
            options.disturbance.body_drag_n_per_m_s if options.disturbance.enabled else 0.0,
        )
        self._aero_dt = self.dt * self._aero_div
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
        self.baro_source = vehicle_barometer(options.baro, rngs.baro, self)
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

    # -- the firmware's variables (views of the compiled loop's state) -------------------
    @property
    def pwm(self) -> tuple[int, int, int, int]:
        """The four motor PWMs the mixer last set."""
        p = self._v
        return (int(p[_V_PWM]), int(p[_V_PWM + 1]), int(p[_V_PWM + 2]), int(p[_V_PWM + 3]))

    @property
    def gyro_deg(self) -> list[float]:
        """The last gyro sample, bias-corrected once calibrated, deg/s (x fwd, y left, z up)."""
        return self._v[_V_GYRO : _V_GYRO + 3].tolist()

    @property
    def acc_g(self) -> list[float]:
        """The last accelerometer sample, in g."""
        return self._v[_V_ACC : _V_ACC + 3].tolist()

    @property
    def euler(self) -> tuple[float, float, float]:
        """The fusion's roll, pitch (+nose up) and yaw, deg, as of its last update."""
        e = self._v
        return (float(e[_V_EULER]), float(e[_V_EULER + 1]), float(e[_V_EULER + 2]))

    @euler.setter
    def euler(self, rpy: tuple[float, float, float]) -> None:
        self._v[_V_EULER : _V_EULER + 3] = rpy

    @property
    def thrust_cmd(self) -> float:
        """The commander's thrust at the last attitude update (0..60000)."""
        return float(self._v[_V_THRUST])

    @thrust_cmd.setter
    def thrust_cmd(self, thrust: float) -> None:
        self._v[_V_THRUST] = thrust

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
        self._v[_V_VBAT] = self.battery.vbat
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
        c = self._ctrl_slice.start
        motors_kernel(self._v, self.data.ctrl, c, pwm[0], pwm[1], pwm[2], pwm[3])

    def _firmware_tick(self, k: int, t: float) -> None:
        ctl = self.controller
        bias = self.calibrator.bias
        do_att = k % self._att_div == 0
        if bias is not None and type(ctl) is AttitudeRateController:
            # The whole tick compiled: IMU, fusion, attitude and rate PIDs, mixer, motors.
            v = self._v
            if bias is not self._bias_seen:
                v[_V_BIAS : _V_BIAS + 3] = bias
                self._bias_seen = bias
            flags = ctl.mode_flags
            if k % self._fus_div == 0:
                flags |= _F_FUSION
            if do_att:
                flags |= _F_ATTITUDE
                cmd = self.commander.command(t)
                v[_V_CMD] = cmd.roll_deg
                v[_V_CMD + 1] = cmd.pitch_deg
                v[_V_CMD + 2] = cmd.yawrate_deg_s
                v[_V_THRUST] = cmd.thrust
            sd, ga, aa, imu_p, fus, two_kp, two_ki, fus_dt, ctrl, c = self._tick_args
            onboard_tick(
                sd,
                ga,
                aa,
                self.imu.next_row(),
                imu_p,
                v,
                fus,
                two_kp,
                two_ki,
                fus_dt,
                ctl.pid,
                ctl.gains,
                ctl.out,
                self._att_dt,
                self._rate_dt,
                ctrl,
                c,
                flags,
            )
            return
        self._firmware_tick_python(k, t, do_att)

    def _firmware_tick_python(self, k: int, t: float, do_att: bool) -> None:
        """The same tick through the Python objects: calibration, and wrapped controllers."""
        sd = self.data.sensordata
        ga, aa = self._gyro_adr, self._acc_adr
        gx, gy, gz, ax, ay, az = self.imu.apply6(
            sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], self._v[_V_RATIO]
        )
        gx, gy, gz = gx * RAD, gy * RAD, gz * RAD
        ax, ay, az = ax * _INV_G, ay * _INV_G, az * _INV_G
        v = self._v
        v[_V_ACC : _V_ACC + 3] = (ax, ay, az)
        cal = self.calibrator
        if not cal.calibrated:
            cal.add(gx, gy, gz)
            v[_V_GYRO : _V_GYRO + 3] = (gx, gy, gz)
            self._set_motors(_OFF)
            return
        bx, by, bz = cal.bias
        gx -= bx
        gy -= by
        gz -= bz
        v[_V_GYRO : _V_GYRO + 3] = (gx, gy, gz)
        if k % self._fus_div == 0:
            self.fusion.update(gx, gy, gz, ax, ay, az, self._fusion_dt)
            self.euler = self.fusion.euler_rpy_deg()
        ctl = self.controller
        if do_att:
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
        if ctl.profile.battery_compensation:
            thrust = compensate(thrust, self.battery.vbat)
        ctl.rate_update(gx, gy, gz)
        self._set_motors(ctl.mix(thrust))

    def _aero_tick(self, t: float) -> None:
        d = self.data
        if self._act_slice is not None:
            self.rotor_thrust = d.act[self._act_slice].tolist()
        else:
            self.rotor_thrust = d.ctrl[self._ctrl_slice].tolist()
        v = self._v
        v[_V_RATIO] = sum(self.rotor_thrust) / (self.mass * G)
        qa, va = self._qadr, self._vadr
        dist = self.disturbance
        dist.step()
        wx, wy, wz = dist.wind_velocity()
        vx, vy, vz = d.qvel[va : va + 3].tolist()
        rx, ry, rz = vx - wx, vy - wy, vz - wz  # air-relative velocity, world frame
        R = d.xmat[self._body].tolist()
        # world -> body: v_B = R^T v_W
        bx = R[0] * rx + R[3] * ry + R[6] * rz
        by = R[1] * rx + R[4] * ry + R[7] * rz
        bz = R[2] * rx + R[5] * ry + R[8] * rz
        fx = fy = fz = 0.0
        drag_xy, drag_z, omega_per_pwm, omega_offset, c = self._drag
        if drag_xy is not None:
            omega_sum = 0.0
            for p in self.pwm:
                if p > 0:
                    omega_sum += omega_per_pwm * p + omega_offset
            fx = -drag_xy * omega_sum * bx
            fy = -drag_xy * omega_sum * by
            fz = -drag_z * omega_sum * bz
        # Rotor drag acts in the rotor plane, h above the centre of mass: tau_B = (0, 0, h) x f_B.
        h = self._rotor_arm_m
        tx, ty, tz = dist.torque
        tx -= h * fy
        ty += h * fx
        # Back to world, plus linear airframe drag against the air-relative velocity.
        d.xfrc_applied[self._force_body] = (
            R[0] * fx + R[1] * fy + R[2] * fz - c * rx,
            R[3] * fx + R[4] * fy + R[5] * fz - c * ry,
            R[6] * fx + R[7] * fy + R[8] * fz - c * rz,
            R[0] * tx + R[1] * ty + R[2] * tz,
            R[3] * tx + R[4] * ty + R[5] * tz,
            R[6] * tx + R[7] * ty + R[8] * tz,
        )
        z = float(d.qpos[qa + 2]) - self.world.rotor_height_offset
        v[_V_SCALE] = self._thrust_scale * ground_effect_gain(z, self.options.aero)
        v[_V_VBAT] = self.battery.update(self.rotor_thrust, self._aero_dt)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if self._contact_gate is not None:
            self._contact_gate.update(t, d.qpos[qa : qa + 3], speed, self._aero_dt)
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
        v = self._v
        if name == "attitude":
            r, p, y = v[_V_EULER : _V_EULER + 3].tolist()
            return Attitude(t, self.fusion.s[:4].copy(), r, p, y)
        if name == "imu":
            return ImuSample(t, v[_V_GYRO : _V_GYRO + 3] / RAD, v[_V_ACC : _V_ACC + 3] * G)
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

# Layout of SimCrazyflie._v, the state shared by the Python tick and the compiled one.
_V_BIAS = 0  # gyro bias from the start-up calibration, deg/s (3)
_V_GYRO = 3  # last gyro sample, deg/s (3)
_V_ACC = 6  # last accelerometer sample, g (3)
_V_EULER = 9  # fusion roll, pitch, yaw, deg (3)
_V_CMD = 12  # commander roll, pitch, yaw rate at the last attitude update (3)
_V_THRUST = 15  # commander thrust at the last attitude update
_V_VBAT = 16  # battery voltage
_V_SCALE = 17  # thrust_scale times the ground-effect gain
_V_RATIO = 18  # total rotor thrust over hover thrust (IMU vibration)
_V_MGAIN = 19  # per-motor imbalance (4)
_V_POLY = 23  # thrust curve coefficients (4)
_V_PWM = 27  # motor PWMs (4)
_V_SIZE = 31

# onboard_tick flags: these two, and the controller's mode_flags
_F_FUSION = 1
_F_ATTITUDE = 2


@njit
def compensate(thrust: float, vbat: float) -> float:
    """Current firmware's battery compensation: scale PWM so thrust is voltage-independent."""
    if vbat <= 2.0:
        return thrust
    return min(65535.0, thrust * 4.2 / vbat)


@njit
def _rotor_thrust(v: np.ndarray, i: int, pwm: int) -> float:
    if pwm <= 0:
        return 0.0
    x = v[_V_VBAT] * (1.0 / 65535.0) * pwm
    f = (
        (v[_V_POLY] + x * (v[_V_POLY + 1] + x * (v[_V_POLY + 2] + x * v[_V_POLY + 3])))
        * v[_V_SCALE]
        * v[_V_MGAIN + i]
    )
    return f if f > 0.0 else 0.0


@njit
def motors_kernel(
    v: np.ndarray, ctrl: np.ndarray, c: int, p0: int, p1: int, p2: int, p3: int
) -> None:
    """PWM to commanded rotor thrust (the thrust curve at the battery voltage) into ``ctrl``."""
    v[_V_PWM] = p0
    v[_V_PWM + 1] = p1
    v[_V_PWM + 2] = p2
    v[_V_PWM + 3] = p3
    ctrl[c] = _rotor_thrust(v, 0, p0)
    ctrl[c + 1] = _rotor_thrust(v, 1, p1)
    ctrl[c + 2] = _rotor_thrust(v, 2, p2)
    ctrl[c + 3] = _rotor_thrust(v, 3, p3)


@njit
def onboard_tick(
    sd: np.ndarray,
    ga: int,
    aa: int,
    noise: np.ndarray,
    imu: np.ndarray,
    v: np.ndarray,
    fusion: np.ndarray,
    two_kp: float,
    two_ki: float,
    fusion_dt: float,
    pid: np.ndarray,
    gains: np.ndarray,
    out: np.ndarray,
    att_dt: float,
    rate_dt: float,
    ctrl: np.ndarray,
    c: int,
    flags: int,
) -> None:
    """One calibrated rate-loop tick: :meth:`SimCrazyflie._firmware_tick_python`, compiled."""
    gx, gy, gz, ax, ay, az = imu_kernel(
        noise, imu, sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], v[_V_RATIO]
    )
    gx = gx * RAD - v[_V_BIAS]
    gy = gy * RAD - v[_V_BIAS + 1]
    gz = gz * RAD - v[_V_BIAS + 2]
    ax, ay, az = ax * _INV_G, ay * _INV_G, az * _INV_G
    v[_V_GYRO] = gx
    v[_V_GYRO + 1] = gy
    v[_V_GYRO + 2] = gz
    v[_V_ACC] = ax
    v[_V_ACC + 1] = ay
    v[_V_ACC + 2] = az
    if flags & _F_FUSION:
        mahony_kernel(fusion, gx, gy, gz, ax, ay, az, fusion_dt, two_kp, two_ki)
        roll, pitch, yaw = mahony_euler(fusion)
        v[_V_EULER] = roll
        v[_V_EULER + 1] = pitch
        v[_V_EULER + 2] = yaw
    on_error = (flags & MODE_ON_ERROR) != 0
    if flags & _F_ATTITUDE:
        if v[_V_THRUST] <= 0.0:
            pid[:] = 0.0
            out[:] = 0.0
            out[3] = v[_V_EULER + 2]
        else:
            attitude_kernel(
                pid,
                gains,
                out,
                v[_V_CMD],
                v[_V_CMD + 1],
                v[_V_CMD + 2],
                v[_V_EULER],
                v[_V_EULER + 1],
                v[_V_EULER + 2],
                att_dt,
                on_error,
                (flags & MODE_YAW_RATE) != 0,
            )
    thrust = v[_V_THRUST]
    if thrust <= 0.0:
        motors_kernel(v, ctrl, c, 0, 0, 0, 0)
        return
    if flags & MODE_VBAT_COMP:
        thrust = compensate(thrust, v[_V_VBAT])
    rate_kernel(pid, gains, out, gx, gy, gz, rate_dt, on_error)
    p0, p1, p2, p3 = mix_kernel(thrust, out[4], out[5], -out[6], (flags & MODE_SHIFT) != 0)
    motors_kernel(v, ctrl, c, p0, p1, p2, p3)
