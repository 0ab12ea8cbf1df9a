"""The Crazyflie's onboard firmware on the simulated vehicle.

:class:`OnboardFirmware` holds the commander, the IMU sampling (with its noise), the gyro-bias
calibration, the Mahony fusion, the attitude and rate PIDs and the mixer, and runs them at the
rates of the firmware profile. What it flies is set by its command mode
(:data:`COMMAND_MODES`):

- ``attitude``: the stock firmware: the commander's roll, pitch and yaw rate go through the
  attitude PID into the rate PID, then the mixer.
- ``rates``: the commander's three angle fields are the desired body rates and go straight
  into the rate PID's desired values, as the firmware's per-axis rate mode does; the rate
  PID, the mixer and the battery compensation still run.
- ``motors``: the four PWMs of :meth:`OnboardFirmware.hold_motors` go to the motors at each
  rate-loop tick; the commander and the PIDs are bypassed (a policy running on board).

Once the gyro is calibrated a tick runs as one compiled kernel
(:func:`~nanoflie.sim.onboard_tick.onboard_tick`); before that, or with :attr:`compiled`
off, it goes through the Python objects (:meth:`tick_python`), with the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from nanoflie.core.constants import DEG_PER_RAD, GRAVITY_M_S2
from nanoflie.core.messages import Attitude, ImuSample
from nanoflie.core.rng import RandomStreams
from nanoflie.firmware.commander import Commander
from nanoflie.firmware.mahony import GyroBiasCalibrator, MahonyFilter, MahonyOptions
from nanoflie.firmware.options import CommanderOptions, GyroBiasOptions
from nanoflie.firmware.stabilizer import AttitudeRateController, FirmwareProfile
from nanoflie.sim.onboard_tick import (
    INV_G,
    TICK_ATTITUDE,
    TICK_FUSION,
    TICK_MOTORS,
    TICK_RATES,
    V_ACC,
    V_BIAS,
    V_CMD,
    V_EULER,
    V_GYRO,
    V_MOTOR_CMD,
    V_PWM,
    V_RATIO,
    V_THRUST,
    V_VBAT,
    compensate,
    motors_kernel,
    onboard_tick,
)
from nanoflie.sim.options import check_physics_dt, rate_loop_divider
from nanoflie.sim.sensors.imu import ImuNoise
from nanoflie.sim.sensors.options import ImuOptions

if TYPE_CHECKING:
    from nanoflie.sim.airframe import Airframe

CommandMode = Literal["attitude", "rates", "motors"]
COMMAND_MODES: tuple[str, ...] = ("attitude", "rates", "motors")
_MODE_FLAGS = {"attitude": 0, "rates": TICK_RATES, "motors": TICK_MOTORS}
_OFF = (0, 0, 0, 0)


class OnboardFirmware:
    """Commander, IMU sampling, fusion, PIDs and mixer, ticked by :meth:`tick`.

    ``state`` is the array shared with the airframe (layout ``V_*`` of
    :mod:`nanoflie.sim.onboard_tick`); the IMU is read from and the rotor thrusts written to
    ``airframe``'s MuJoCo data.
    """

    def __init__(
        self,
        profile: FirmwareProfile,
        options: tuple[CommanderOptions, GyroBiasOptions, ImuOptions],
        rngs: RandomStreams,
        airframe: Airframe,
        state: np.ndarray,
    ):
        commander_options, gyro_bias_options, imu_options = options
        self.profile = profile
        self._set_dividers(profile, airframe.dt)
        self.controller = AttitudeRateController(profile)
        self.commander = Commander(commander_options)
        self.fusion = MahonyFilter(MahonyOptions(profile.mahony_two_kp, profile.mahony_two_ki))
        self.calibrator = GyroBiasCalibrator(gyro_bias_options)
        self.imu = ImuNoise(imu_options, rngs.imu, profile.rate_hz)
        self.state = state
        self.compiled = True  # False: every tick through the Python objects (tests, debugging)
        self._mode: CommandMode = "attitude"
        self._mode_flags = 0
        self._bias_seen: tuple[float, float, float] | None = None
        d = airframe.data
        self._sd, self._ctrl, self._c = d.sensordata, d.ctrl, airframe.ctrl_start
        self._ga, self._aa = airframe.gyro_adr, airframe.acc_adr

    def _set_dividers(self, profile: FirmwareProfile, dt: float) -> None:
        rate_div = rate_loop_divider(dt, profile.rate_hz)
        if rate_div is None:
            check_physics_dt(dt, profile.name)  # raises, listing the steps that divide it
        self.rate_div = rate_div  # physics steps per rate-loop tick
        self._att_div = round(profile.rate_hz / profile.attitude_hz) * rate_div
        self._fus_div = round(profile.rate_hz / profile.fusion_hz) * rate_div
        self._fusion_dt = 1.0 / profile.fusion_hz
        self._att_dt = 1.0 / profile.attitude_hz
        self._rate_dt = 1.0 / profile.rate_hz

    # -- the command mode -------------------------------------------------------------------
    @property
    def command_mode(self) -> CommandMode:
        return self._mode

    def set_command_mode(self, mode: CommandMode) -> None:
        """Select what the firmware flies: see the module docstring."""
        if mode not in _MODE_FLAGS:
            raise ValueError(f"unknown command mode {mode!r}; allowed: {', '.join(COMMAND_MODES)}")
        self._mode = mode
        self._mode_flags = _MODE_FLAGS[mode]

    def hold_motors(self, pwm: Sequence[int]) -> None:
        """The four PWMs (M1..M4, 0..65535) the ``motors`` mode applies from the next tick."""
        if len(pwm) != 4:
            raise ValueError(f"hold_motors takes four PWMs (M1..M4), got {len(pwm)}")
        self.state[V_MOTOR_CMD : V_MOTOR_CMD + 4] = [int(p) for p in pwm]

    # -- the tick ---------------------------------------------------------------------------
    def tick(self, k: int, t: float) -> None:
        """The rate-loop tick at physics step ``k`` (time ``t``)."""
        bias = self.calibrator.bias
        if bias is None or not self.compiled:
            self.tick_python(k, t)
            return
        v, ctl = self.state, self.controller
        if bias is not self._bias_seen:
            v[V_BIAS : V_BIAS + 3] = bias
            self._bias_seen = bias
        flags = ctl.mode_flags | self._mode_flags
        if k % self._fus_div == 0:
            flags |= TICK_FUSION
        if k % self._att_div == 0 and self._mode != "motors":
            flags |= TICK_ATTITUDE
            self._take_command(t)
        fus = self.fusion
        onboard_tick(
            self._sd,
            self._ga,
            self._aa,
            self.imu.next_row(),
            self.imu.p,
            v,
            fus.s,
            fus.options.two_kp,
            fus.options.two_ki,
            self._fusion_dt,
            ctl.pid,
            ctl.gains,
            ctl.out,
            self._att_dt,
            self._rate_dt,
            self._ctrl,
            self._c,
            flags,
        )

    def _take_command(self, t: float) -> None:
        """The commander's command at ``t`` into the shared state."""
        cmd = self.commander.command(t)
        v = self.state
        v[V_CMD] = cmd.roll_deg
        v[V_CMD + 1] = cmd.pitch_deg
        v[V_CMD + 2] = cmd.yawrate_deg_s
        v[V_THRUST] = cmd.thrust

    def _calibrated_sample(self) -> tuple[float, float, float, float, float, float] | None:
        """One IMU sample into the shared state, the gyro bias-corrected; None (motors off)
        while the start-up gyro calibration still collects samples."""
        gx, gy, gz, ax, ay, az = self._sample_imu()
        v = self.state
        v[V_ACC : V_ACC + 3] = (ax, ay, az)
        cal = self.calibrator
        if not cal.calibrated:
            cal.add(gx, gy, gz)
            v[V_GYRO : V_GYRO + 3] = (gx, gy, gz)
            self._set_motors(_OFF)
            return None
        bx, by, bz = cal.bias
        gx -= bx
        gy -= by
        gz -= bz
        v[V_GYRO : V_GYRO + 3] = (gx, gy, gz)
        return gx, gy, gz, ax, ay, az

    def tick_python(self, k: int, t: float) -> None:
        """:meth:`tick` through the Python objects: the gyro calibration runs here."""
        sample = self._calibrated_sample()
        if sample is None:
            return
        gx, gy, gz, ax, ay, az = sample
        v = self.state
        if k % self._fus_div == 0:
            self.fusion.update(gx, gy, gz, ax, ay, az, self._fusion_dt)
            v[V_EULER : V_EULER + 3] = self.fusion.euler_rpy_deg()
        if self._mode == "motors":
            m = V_MOTOR_CMD
            self._set_motors((int(v[m]), int(v[m + 1]), int(v[m + 2]), int(v[m + 3])))
            return
        if k % self._att_div == 0:
            self._attitude_python(t)
        self._rates_and_mix_python(gx, gy, gz)

    def _sample_imu(self) -> tuple[float, float, float, float, float, float]:
        """One IMU sample: gyro deg/s (raw, before the bias), accelerometer g."""
        sd, ga, aa = self._sd, self._ga, self._aa
        gx, gy, gz, ax, ay, az = self.imu.apply6(
            sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], self.state[V_RATIO]
        )
        return (
            gx * DEG_PER_RAD,
            gy * DEG_PER_RAD,
            gz * DEG_PER_RAD,
            ax * INV_G,
            ay * INV_G,
            az * INV_G,
        )

    def _attitude_python(self, t: float) -> None:
        cmd = self.commander.command(t)
        self.thrust_cmd = cmd.thrust
        ctl = self.controller
        roll, pitch, yaw = self.euler
        if cmd.thrust <= 0.0:
            ctl.reset(yaw)
        elif self._mode == "rates":
            ctl.roll_rate_desired = cmd.roll_deg
            ctl.pitch_rate_desired = cmd.pitch_deg
            ctl.yaw_rate_desired = cmd.yawrate_deg_s
        else:
            ctl.attitude_update(cmd, roll, pitch, yaw)

    def _rates_and_mix_python(self, gx: float, gy: float, gz: float) -> None:
        thrust = self.thrust_cmd
        if thrust <= 0.0:
            self._set_motors(_OFF)
            return
        ctl = self.controller
        if ctl.profile.battery_compensation:
            thrust = compensate(thrust, self.state[V_VBAT])
        ctl.rate_update(gx, gy, gz)
        self._set_motors(ctl.mix(thrust))

    def _set_motors(self, pwm: tuple[int, int, int, int]) -> None:
        """Commanded rotor thrusts; the lag is the actuators' filterexact dynamics."""
        motors_kernel(self.state, self._ctrl, self._c, pwm[0], pwm[1], pwm[2], pwm[3])

    # -- the firmware's variables (views of the shared state) --------------------------------
    @property
    def pwm(self) -> tuple[int, int, int, int]:
        """The four motor PWMs the mixer last set."""
        p = self.state
        return (int(p[V_PWM]), int(p[V_PWM + 1]), int(p[V_PWM + 2]), int(p[V_PWM + 3]))

    @property
    def gyro_deg(self) -> list[float]:
        """The last gyro sample, bias-corrected once calibrated, deg/s (x fwd, y left, z up)."""
        return self.state[V_GYRO : V_GYRO + 3].tolist()

    @property
    def acc_g(self) -> list[float]:
        """The last accelerometer sample, in g."""
        return self.state[V_ACC : V_ACC + 3].tolist()

    @property
    def euler(self) -> tuple[float, float, float]:
        """The fusion's roll, pitch (+nose up) and yaw, deg, as of its last update."""
        e = self.state
        return (float(e[V_EULER]), float(e[V_EULER + 1]), float(e[V_EULER + 2]))

    @euler.setter
    def euler(self, rpy: tuple[float, float, float]) -> None:
        self.state[V_EULER : V_EULER + 3] = rpy

    @property
    def thrust_cmd(self) -> float:
        """The commander's thrust at the last attitude update (0..60000)."""
        return float(self.state[V_THRUST])

    @thrust_cmd.setter
    def thrust_cmd(self, thrust: float) -> None:
        self.state[V_THRUST] = thrust

    # -- telemetry --------------------------------------------------------------------------
    def attitude_message(self, t: float) -> Attitude:
        r, p, y = self.state[V_EULER : V_EULER + 3].tolist()
        return Attitude(t, self.fusion.s[:4].copy(), r, p, y)

    def imu_message(self, t: float) -> ImuSample:
        v = self.state
        return ImuSample(
            t, v[V_GYRO : V_GYRO + 3] / DEG_PER_RAD, v[V_ACC : V_ACC + 3] * GRAVITY_M_S2
        )
