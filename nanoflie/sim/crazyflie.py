"""A simulated Crazyflie: the airframe, the onboard firmware and the radio, stepped together.

:class:`SimCrazyflie` implements the :class:`~nanoflie.core.ports.Vehicle` port. It composes

- the :class:`~nanoflie.sim.airframe.Airframe`: the MuJoCo body, the motors (a first-order
  lag, scaled by the battery voltage, the ground effect and a per-motor imbalance), the
  battery and the aerodynamics;
- the :class:`~nanoflie.sim.onboard.OnboardFirmware`: commander, IMU sampling, Mahony fusion,
  the attitude and rate PIDs and the mixer at the rates of the firmware profile, in one of
  the command modes ``attitude``, ``rates`` or ``motors`` (:meth:`SimCrazyflie.set_command_mode`);
- the :class:`~nanoflie.sim.radio.Radio`: setpoints travel over a delayed, lossy uplink into
  the commander, and telemetry comes back at the configured rates.

The 500 Hz tick runs as one compiled kernel (:func:`~nanoflie.sim.onboard_tick.onboard_tick`,
through ``nanoflie.core.jit``) built from the same kernels the Python objects call, so it stays far
above real time (``nanoflie bench physics``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from time import perf_counter as _perf_counter

import mujoco
import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.messages import Baro, MotorOutput, Setpoint
from nanoflie.core.rng import RandomStreams
from nanoflie.firmware.cf2.stack import Cf2Stack
from nanoflie.firmware.stabilizer import get_profile
from nanoflie.sim.airframe import YAW_SIGN, Airframe, TruthState
from nanoflie.sim.fast_step import FastStepper
from nanoflie.sim.onboard import COMMAND_MODES, CommandMode, OnboardFirmware
from nanoflie.sim.onboard_cf2 import Cf2OnboardFirmware, MocapBridge
from nanoflie.sim.options import (
    TelemetryOptions,
    VehicleOptions,
)
from nanoflie.sim.radio import Radio
from nanoflie.sim.sensors.baro import VehicleBarometer, make_barometers
from nanoflie.sim.sensors.options import BaroOptions
from nanoflie.sim.world import World

__all__ = [
    "COMMAND_MODES",
    "YAW_SIGN",
    "SimCrazyflie",
    "TelemetryOptions",
    "TruthState",
    "VehicleOptions",
]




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
        self.model, self._data = world.model, world.data
        self.fast: FastStepper | None = None  # set below for world.physics: freeflight
        self.dt = float(world.model.opt.timestep)
        self.t = 0.0
        self._step = 0
        self.airframe = Airframe(world, options, rngs)
        firmware_cls = Cf2OnboardFirmware if options.firmware == "cf2" else OnboardFirmware
        self.firmware = firmware_cls(
            get_profile(options.firmware),
            (options.commander, options.gyro_bias, options.imu),
            rngs,
            self.airframe,
            self.airframe.state,
        )
        self.mocap_bridge = (
            MocapBridge(options.extpos_mocap, rngs.pose.spawn(1)[0], self)
            if options.extpos_from_mocap
            else None
        )
        fw, af = self.firmware, self.airframe
        sources = {
            "attitude": fw.attitude_message,
            "imu": fw.imu_message,
            "baro": self._baro_message,
            "battery": af.battery_message,
        }
        self.radio = Radio(options.telemetry, options.link, rngs, sources)
        self.step_wall_s = 0.0  # wall time spent in step_until (physics and firmware)
        self.baro_source = vehicle_barometer(options.baro, rngs.baro, self)
        if isinstance(self.firmware, Cf2OnboardFirmware):  # after the vehicle's own draws
            self.firmware.attach_barometer(self.baro_source, rngs)
        mujoco.mj_forward(self.model, self._data)
        # world.physics: freeflight: intervals run compiled where they can (nanoflie.sim.fast_step)
        self.fast = FastStepper(self) if world.options.physics == "freeflight" else None

    @property
    def data(self) -> mujoco.MjData:
        """The world's ``MjData``, its derived quantities up to date (see :meth:`FastStepper.resync
        <nanoflie.sim.fast_step.FastStepper.resync>`)."""
        fast = self.fast
        if fast is not None and fast.resync_due:
            fast.resync()
        return self._data

    @property
    def cf2_stack(self) -> Cf2Stack | None:
        """The current firmware's stack (the ``cf2`` profile), or None on ``cf1_2014``."""
        return getattr(self.firmware, "stack", None)

    # -- the Vehicle port ---------------------------------------------------------------
    def send_setpoint(self, setpoint: Setpoint) -> None:
        self.radio.send(self.t, setpoint)

    def telemetry(self) -> Iterable[object]:
        return self.radio.received(self.t)

    def stop_telemetry(self) -> None:
        """Send no more telemetry; the radio load (and so the latency) stays as configured."""
        self.radio.stop_telemetry()

    # -- ground truth and state ---------------------------------------------------------
    def truth(self) -> TruthState:
        return self.airframe.truth(self.t)

    @property
    def ncon(self) -> int:
        """MuJoCo's contact count as the last physics step left it (0 after a free-flight step)."""
        fast = self.fast
        if fast is not None and fast.resync_due:
            return 0
        return self._data.ncon

    def truth_pose(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t, p_BinW, q_WtoB_wxyz)``: the true pose now (copies), as mocap samples it."""
        return self.airframe.truth_pose(self.t)

    def set_state(
        self,
        p_BinW: Sequence[float] | None = None,
        q_WtoB_wxyz: Sequence[float] | None = None,
        v_BinW: Sequence[float] | None = None,
        omega_B: Sequence[float] | None = None,
    ) -> None:
        """Place the body (the parts given; the rest stay) and recompute MuJoCo's derived state."""
        if self.fast is not None:
            self.fast.resync_due = False
        self.airframe.set_state(p_BinW, q_WtoB_wxyz, v_BinW, omega_B)

    def set_rotor_thrust(self, thrust_n: float | Sequence[float]) -> None:
        """The rotors produce ``thrust_n`` (N, one value or four) now: lag state and command."""
        self.airframe.set_rotor_thrust(thrust_n)

    # -- what the firmware flies ----------------------------------------------------------
    @property
    def command_mode(self) -> CommandMode:
        """``attitude`` (stock), ``rates`` or ``motors``: see :mod:`nanoflie.sim.onboard`."""
        return self.firmware.command_mode

    def set_command_mode(self, mode: CommandMode) -> None:
        self.firmware.set_command_mode(mode)

    def hold_motors(self, pwm: Sequence[int]) -> None:
        """The four PWMs (M1..M4) the ``motors`` command mode applies from the next tick."""
        self.firmware.hold_motors(pwm)

    def set_gains(self, **changes) -> None:
        self.firmware.controller.set_gains(**changes)

    # -- the components' parts, by their old names ------------------------------------------
    profile = property(lambda self: self.firmware.profile)
    controller = property(lambda self: self.firmware.controller)
    commander = property(lambda self: self.firmware.commander)
    fusion = property(lambda self: self.firmware.fusion)
    calibrator = property(lambda self: self.firmware.calibrator)
    imu = property(lambda self: self.firmware.imu)
    battery = property(lambda self: self.airframe.battery)
    disturbance = property(lambda self: self.airframe.disturbance)
    motor_gain = property(lambda self: self.airframe.motor_gain)
    mass = property(lambda self: self.airframe.mass)
    rotor_thrust = property(lambda self: self.airframe.rotor_thrust)
    max_contact_speed = property(lambda self: self.airframe.max_contact_speed)
    uplink = property(lambda self: self.radio.uplink)
    downlink = property(lambda self: self.radio.downlink)
    downlink_bytes_s = property(lambda self: self.radio.downlink_bytes_s)

    # -- the firmware's variables -----------------------------------------------------------
    @property
    def pwm(self) -> tuple[int, int, int, int]:
        """The four motor PWMs the mixer last set."""
        return self.firmware.pwm

    @property
    def thrust_fraction(self) -> float:
        """Mean PWM over 65535: the 'throttle' of thesis fig. 7.2."""
        return sum(self.pwm) / (4 * 65535.0)

    @property
    def gyro_deg(self) -> list[float]:
        """The last gyro sample, bias-corrected once calibrated, deg/s (x fwd, y left, z up)."""
        return self.firmware.gyro_deg

    @property
    def acc_g(self) -> list[float]:
        """The last accelerometer sample, in g."""
        return self.firmware.acc_g

    @property
    def euler(self) -> tuple[float, float, float]:
        """The fusion's roll, pitch (+nose up) and yaw, deg, as of its last update."""
        return self.firmware.euler

    @euler.setter
    def euler(self, rpy: tuple[float, float, float]) -> None:
        self.firmware.euler = rpy

    @property
    def thrust_cmd(self) -> float:
        """The commander's thrust at the last attitude update (0..60000)."""
        return self.firmware.thrust_cmd

    @thrust_cmd.setter
    def thrust_cmd(self, thrust: float) -> None:
        self.firmware.thrust_cmd = thrust

    def motor_output(self) -> MotorOutput:
        return MotorOutput(self.t, self.pwm)

    # -- stepping -------------------------------------------------------------------------
    def step_until(self, t_end: float) -> None:
        """Advance physics and firmware to ``t_end`` (in whole physics steps).

        With ``world.physics: freeflight`` an interval the compiled path can take runs in one
        call (:mod:`nanoflie.sim.fast_step`); otherwise, and by default, the loop below runs.
        """
        w0 = _perf_counter()
        n = int(round((t_end - self.t) / self.dt))
        fast = self.fast
        if fast is not None and n > 0 and fast.usable():
            fast.advance(n)
            k = self._step + n
            self._step = k
            self.t = k * self.dt
            self.step_wall_s += _perf_counter() - w0
            return
        if self.fast is not None:
            self.fast.mujoco_path()
        m, d = self.model, self._data
        step = mujoco.mj_step
        uplink, commander = self.radio.uplink, self.firmware.commander
        bridge = self.mocap_bridge
        tick, af, radio = self.firmware.tick, self.airframe, self.radio
        rate_div, aero_div = self.firmware.rate_div, af.aero_div
        k = self._step
        dt = self.dt
        af.sync_battery()
        for _ in range(n):
            t = k * dt
            if uplink.next_arrival() <= t:
                for sp in uplink.pop_ready(t):
                    commander.receive(sp, t)
            if bridge is not None:
                bridge.at(t)
            if k % rate_div == 0:
                tick(k, t)
            if k % aero_div == 0:
                af.aero_tick(t)
                radio.telemetry_tick(t)
            step(m, d)
            k += 1
        self._step = k
        self.t = k * dt
        self.step_wall_s += _perf_counter() - w0

    def _baro_message(self, t: float) -> Baro | None:
        if self.baro_source is None:
            return None
        sample = self.baro_source(t)
        return sample if isinstance(sample, Baro) else None


def vehicle_barometer(
    options: BaroOptions, rng: np.random.Generator, vehicle: SimCrazyflie
) -> VehicleBarometer | None:
    """The vehicle's barometers, reading its height and rotor thrust (None if disabled)."""
    if not options.enabled:
        return None
    qz = vehicle.world.qpos_adr + 2
    qpos = vehicle.data.qpos
    rotor_offset = vehicle.world.rotor_height_offset
    weight = vehicle.mass * GRAVITY_M_S2

    def height() -> float:
        return float(qpos[qz])

    def rotor_height() -> float:
        return float(qpos[qz]) - rotor_offset

    def thrust_ratio() -> float:
        return sum(vehicle.rotor_thrust) / weight

    return make_barometers(options, rng, height, rotor_height, thrust_ratio)
