"""The ``cf2`` profile's onboard firmware: the current firmware's stack on the vehicle.

:class:`Cf2OnboardFirmware` keeps what :class:`~nanoflie.sim.onboard.OnboardFirmware` does
on the sensor side (the IMU sampling and its noise, the start-up gyro-bias calibration) and,
in the ``attitude`` command mode, hands every calibrated 500 Hz sample to the
:class:`~nanoflie.firmware.cf2.stack.Cf2Stack` (estimator, commanders, supervisor,
``controllerPid``, power distribution); the stack's four PWMs go to the motors through the
same thrust curve. The commander's RPYT packets go into the stack's RPYT decoder. The
``rates`` and ``motors`` command modes (the gym environments' action levels) stay on the
base class's path: its rate PID with the cf2 gains, or the held PWMs.

The barometer the stack reads (:func:`stack_barometer`) is the vehicle's barometer model
(same noise, resolution, room weather and rotor wash) converting at the BMP3xx's 50 Hz, on a
stream of its own: the stack reads it on its own 50 Hz steps only, so its samples (and the
``baro.*`` the CRTP side logs from the stack) are fixed by the simulated time, and the
vehicle's own barometer (``vehicle.baro_source``, the thesis telemetry) draws exactly as it
did.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from nanoflie.core.messages import Attitude
from nanoflie.core.rng import RandomStreams
from nanoflie.firmware.cf2.baro_driver import SENSORS_READ_BARO_HZ, scale_baro
from nanoflie.firmware.cf2.stack import Cf2Stack
from nanoflie.firmware.commander import Commander
from nanoflie.firmware.options import CommanderOptions, GyroBiasOptions
from nanoflie.firmware.stabilizer import FirmwareProfile
from nanoflie.sim.mocap import MocapSource
from nanoflie.sim.onboard import OnboardFirmware
from nanoflie.sim.onboard_tick import V_EULER, V_THRUST, V_VBAT
from nanoflie.sim.options import MocapOptions
from nanoflie.sim.sensors.baro import Ms5611
from nanoflie.sim.sensors.options import ImuOptions

if TYPE_CHECKING:
    from nanoflie.sim.airframe import Airframe
    from nanoflie.sim.sensors.baro import VehicleBarometer


def stack_barometer(vehicle_baro: VehicleBarometer, rng: np.random.Generator) -> Ms5611:
    """The barometer the stack's driver reads: ``vehicle_baro``'s model (its noise,
    resolution, offset, weather, height and rotor wash) converting pressure and temperature
    at ``SENSORS_READ_BARO_HZ`` (``BMP3_ODR_50_HZ``), drawing from ``rng``."""
    b = vehicle_baro
    return Ms5611(
        b.osr,
        b.weather,
        rng,
        b.height_fn,
        b.wash_fn,
        pressure_hz=SENSORS_READ_BARO_HZ,
        temperature_hz=SENSORS_READ_BARO_HZ,
        site_asl_m=b.site_asl_m,
        offset_pa=b.offset_pa,
        quantum_pa=b.quantum_pa,
        quantum_c=b.quantum_c,
        wash_turbulence=b.wash_turbulence,
    )


class StackCommander(Commander):
    """The vehicle's commander for the cf2 stack: each packet also goes to the stack's RPYT
    decoder (the legacy commander keeps serving the ``rates`` command mode)."""

    def __init__(self, options: CommanderOptions, stack: Cf2Stack):
        super().__init__(options)
        self.stack = stack

    def receive_wire(
        self, t: float, roll: float, pitch_wire: float, yawrate: float, thrust: int
    ) -> None:
        super().receive_wire(t, roll, pitch_wire, yawrate, thrust)
        if all(map(math.isfinite, (roll, pitch_wire, yawrate))):  # as the legacy path, drop NaN
            self.stack.receive_rpyt(t, roll, pitch_wire, yawrate, int(thrust))


class Cf2OnboardFirmware(OnboardFirmware):
    """:class:`OnboardFirmware` with the current firmware's stack in the ``attitude`` mode."""

    def __init__(
        self,
        profile: FirmwareProfile,
        options: tuple[CommanderOptions, GyroBiasOptions, ImuOptions],
        rngs: RandomStreams,
        airframe: Airframe,
        state: np.ndarray,
        device: str = "Crazyflie 2.1",
    ):
        super().__init__(profile, options, rngs, airframe, state)
        self.stack = Cf2Stack(self.fusion, device)
        self.commander = StackCommander(options[0], self.stack)
        self.barometer: Ms5611 | None = None

    def attach_barometer(self, vehicle_baro: VehicleBarometer | None, rngs: RandomStreams) -> None:
        """Give the stack its barometer (:func:`stack_barometer`; None: no barometer, the
        estimator's altitude sees 0). Its stream is the next child of ``rngs.baro``, so call
        this after the vehicle's own barometer took its children."""
        if vehicle_baro is None:
            self.barometer = None
            return
        self.barometer = stack_barometer(vehicle_baro, rngs.baro.spawn(1)[0])

    def tick(self, k: int, t: float) -> None:
        if self._mode != "attitude":
            super().tick(k, t)
            return
        sample = self._calibrated_sample()
        if sample is None:
            return
        gx, gy, gz, ax, ay, az = sample
        v = self.state
        stack = self.stack
        stack.set_battery(v[V_VBAT])
        stack.feed_imu((ax, ay, az), (gx, gy, gz))
        if self.barometer is not None and stack.baro_due:
            b = self.barometer.sample(t)
            r = scale_baro(b.pressure_pa, b.temperature_c)
            stack.feed_baro(r.asl_m, r.pressure_mbar, r.temperature_c)
        stack.tick(t)
        a = stack.state.attitude
        v[V_EULER : V_EULER + 3] = (a.roll, a.pitch, a.yaw)
        v[V_THRUST] = stack.control.thrust
        self._set_motors(stack.motor_pwm)

    def attitude_message(self, t: float) -> Attitude:
        """The stack's attitude estimate (complementary or Kalman, as selected)."""
        if self._mode != "attitude":
            return super().attitude_message(t)
        q = self.stack.state.attitude_quaternion
        r, p, y = self.state[V_EULER : V_EULER + 3].tolist()
        return Attitude(t, np.array([q.w, q.x, q.y, q.z]), r, p, y)


class MocapBridge:
    """The vehicle's own motion capture streamed to its Kalman estimator as external
    positions (``locSrv`` port 6, channel 0), as crazyswarm's mocap bridge does: samples at
    the mocap's rate, noise and lag (:class:`~nanoflie.sim.mocap.MocapSource`), each one
    queued through :meth:`Cf2Stack.extpos <nanoflie.firmware.cf2.stack.Cf2Stack.extpos>`
    when it arrives. ``vehicle`` is the :class:`~nanoflie.sim.crazyflie.SimCrazyflie`."""

    def __init__(self, options: MocapOptions, rng: np.random.Generator, vehicle):
        self._t = 0.0
        self._vehicle = vehicle
        self.source = MocapSource(options, rng, self._truth)
        self.sent = 0

    def _truth(self) -> tuple[float, np.ndarray, np.ndarray]:
        return self._vehicle.airframe.truth_pose(self._t)

    def at(self, t: float) -> None:
        """Called at every physics step ``t``: sample when due, deliver what has arrived."""
        src = self.source
        if t + 1e-12 >= src.next_sample_t:
            self._t = t
            src.sample()
        if src.next_arrival_t() <= t + 1e-12:
            stack = self._vehicle.cf2_stack
            for pose in src.poses(t):
                x, y, z = (float(c) for c in pose.p_BinW)
                stack.extpos(t, x, y, z)
                self.sent += 1
