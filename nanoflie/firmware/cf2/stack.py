"""The current firmware's stabilizer loop (``stabilizer.c``) on the simulated vehicle.

:class:`Cf2Stack` is what the CRTP layer talks to (``nanoflie/crtp``) and what the
vehicle's onboard firmware ticks. Each 500 Hz :meth:`Cf2Stack.tick` is one of the
firmware's 1 kHz steps (the even ones: ``stabilizerStep`` advances by 2, so every 500 Hz,
250 Hz, 100 Hz and 25 Hz task runs on the steps it runs on in the C), in the C's order:
estimator (complementary or Kalman, by ``stabilizer.estimator``), the high-level
commander's setpoint, the commander, the supervisor and its setpoint override,
``controllerPid``, then the power distribution unless the supervisor stops the motors.

Conventions: ``t`` is the simulated time in seconds; the firmware's uptime in ms is
``round(t * 1000)``. Positions in metres in the world frame (x forward, y left, z up), yaw in
degrees unless a name says ``_rad``. Every method is called with the vehicle's lock held.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable

import numpy as np

from nanoflie.firmware.cf2 import console
from nanoflie.firmware.cf2.baro_driver import baro_read_due
from nanoflie.firmware.cf2.commander import Commander, RpytDecoder
from nanoflie.firmware.cf2.complementary import ComplementaryEstimator
from nanoflie.firmware.cf2.console import RELEASE
from nanoflie.firmware.cf2.controller import ControllerPid
from nanoflie.firmware.cf2.guard import first_nonfinite, setpoint_fields, to_int
from nanoflie.firmware.cf2.hl_commander import HighLevelCommander
from nanoflie.firmware.cf2.kalman import KalmanEstimator
from nanoflie.firmware.cf2.power import cap, legacy
from nanoflie.firmware.cf2.stack_variables import stack_variables
from nanoflie.firmware.cf2.supervisor import State as SupState
from nanoflie.firmware.cf2.supervisor import Supervisor
from nanoflie.firmware.cf2.types import Control, FirmwareVariable, SensorData, Setpoint, State, Vec3
from nanoflie.firmware.mahony import MahonyFilter

# commander.h: the priorities of the setpoint sources (the firmware's values: a CRTP
# setpoint outranks the high-level commander; notify-setpoints-stop relaxes to the lowest).
PRIORITY_DISABLE = 0
PRIORITY_HIGHLEVEL = 1  # the high-level commander (COMMANDER_PRIORITY_HIGHLEVEL)
PRIORITY_LOWLEVEL = 2  # CRTP setpoints, RPYT and generic (COMMANDER_PRIORITY_CRTP)
PRIORITY_EXTRX = 3

ESTIMATOR_AUTO, ESTIMATOR_COMPLEMENTARY, ESTIMATOR_KALMAN = 0, 1, 2
ESTIMATOR_NAMES = {ESTIMATOR_COMPLEMENTARY: "Complementary", ESTIMATOR_KALMAN: "Kalman"}
CONTROLLER_AUTO, CONTROLLER_PID = 0, 1
SIMULATOR_NOTE = "(nanoflie sim)"  # after the release in the version string
EINVAL = 22  # newlib's errno: a high-level command with a NaN or infinite argument




class Cf2Stack:
    """The ``cf2`` profile's onboard firmware: see the module docstring for the contract.

    ``fusion`` is the vehicle's Mahony filter (the complementary estimator's attitude);
    ``device`` names the platform in the boot banner. Feed :meth:`feed_imu` (and, when the
    vehicle has one, :meth:`feed_baro`) and :meth:`set_battery` before each :meth:`tick`;
    the tick leaves the four motor PWMs in :attr:`motor_pwm`.
    """

    def __init__(self, fusion=None, device: str = "Crazyflie 2.1"):
        self._legacy, self._cap = legacy, cap
        self.t = 0.0
        self.step = 0  # stabilizerStep of the last tick (even: 2, 4, ...)
        self.started = False
        self.device = device  # the platform's device type name
        self._console = [console.banner(device)]
        self.fusion = fusion if fusion is not None else MahonyFilter()
        self.hl = HighLevelCommander()
        self.commander = Commander(self.hl.stop_planner, self.hl.tell_state)
        self.controller = ControllerPid()
        self.rpyt = RpytDecoder(self._reset_position_pids)
        self.kalman = KalmanEstimator(0, self._print)
        self.complementary = ComplementaryEstimator(self.fusion)
        self.supervisor = Supervisor(lambda: self.motor_pwm, self._hl_bits, self._print)
        self.sensors = SensorData()
        self.sensors.acc.z = 1.0
        self.state = State()
        self.setpoint = Setpoint()
        self.control = Control()
        self.estimator_param = ESTIMATOR_AUTO  # stabilizer.estimator as written
        self.estimator = ESTIMATOR_COMPLEMENTARY  # what runs (no deck asks for another)
        self.controller_param = CONTROLLER_AUTO
        self.ext_pos_std = 0.01  # locSrv.extPosStdDev
        self.ext_quat_std = 4.5e-3  # locSrv.extQuatStdDev
        self.ext_pose = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # locSrv.x..qw
        self.ext_pos = [0.0, 0.0, 0.0]  # ext_pos.X..Z
        self.ext_tick_ms = 0
        self.vbat = 4.2
        self.motor_req = (0, 0, 0, 0)  # motor.m1req..m4req (battery-compensated, uncapped)
        self.motor_pwm = (0, 0, 0, 0)
        self.idle_thrust_param = 0  # powerDist.idleThrust (forced to 0 without arming)
        self.refused_inputs: Counter[str] = Counter()  # non-finite inputs dropped, by kind
        self.faults: Counter[str] = Counter()  # exceptions in the loop, by type (see tick)
        self._told: set[str] = set()  # kinds already explained on the console
        self._hl_invalid_seen = 0
        self._print(f"ESTIMATOR: Using {ESTIMATOR_NAMES[self.estimator]} (1) estimator\n")
        self._print("CONTROLLER: Using PID (1) controller\n")
        self._print(console.AFTER_INIT)

    # -- inputs from the vehicle ---------------------------------------------------------------
    def feed_imu(
        self, acc_g: tuple[float, float, float], gyro_deg: tuple[float, float, float]
    ) -> None:
        """One IMU sample (``sensorsAcquire``): accelerometer in g, gyro in deg/s, body
        frame x forward, y left, z up, the gyro bias already removed."""
        s = self.sensors
        s.acc.x, s.acc.y, s.acc.z = acc_g
        s.gyro.x, s.gyro.y, s.gyro.z = gyro_deg
        if self.estimator == ESTIMATOR_KALMAN:  # the complementary one drops the queue
            self.kalman.add_imu(acc_g, gyro_deg)

    @property
    def baro_due(self) -> bool:
        """Whether the sensor task reads the barometer before the next :meth:`tick` (every
        20th 1 kHz step, 50 Hz: :mod:`~nanoflie.firmware.cf2.baro_driver`)."""

        return baro_read_due(self.step + 2)

    def feed_baro(
        self, asl_m: float, pressure_mbar: float = 0.0, temperature_c: float = 0.0
    ) -> None:
        """One barometer reading as the driver scaled it (``baro_t``: asl in m, pressure in
        mbar). The complementary estimator's altitude filter reads the latest one at 100 Hz;
        the Kalman estimator ignores it, as the default build does."""
        s = self.sensors
        s.baro_asl, s.baro_pressure, s.baro_temperature = asl_m, pressure_mbar, temperature_c

    def set_battery(self, vbat: float) -> None:
        self.vbat = float(vbat)

    # -- commanders (CRTP ports 3, 7, 8) ------------------------------------------------------
    def receive_rpyt(
        self, t: float, roll: float, pitch_wire: float, yawrate: float, thrust: int
    ) -> None:
        """A legacy 3:0 setpoint as on the wire (``crtp_commander_rpyt.c``). A NaN or
        infinite angle or rate is refused (:meth:`refuse_nonfinite`)."""
        if self.refuse_nonfinite("RPYT setpoint", (("roll", roll), ("pitch", pitch_wire),
                                                   ("yawrate", yawrate))):
            return
        sp = self.rpyt.decode(roll, pitch_wire, yawrate, thrust, self.commander.priority)
        self.commander.set_setpoint(t, sp, PRIORITY_LOWLEVEL)

    def set_setpoint(self, t: float, setpoint: Setpoint, priority: int = PRIORITY_LOWLEVEL) -> None:
        """``commanderSetSetpoint``: a decoded generic setpoint (``crtp_commander_generic.c``).
        One with a NaN or infinite field is refused (:meth:`refuse_nonfinite`)."""
        if self.refuse_nonfinite("setpoint", setpoint_fields(setpoint)):
            return
        self.commander.set_setpoint(t, setpoint, priority)

    def notify_setpoints_stop(self, t: float, remain_valid_ms: int) -> None:
        """``commanderRelaxPriority``: the low-level stream ended; the HL commander may fly.
        ``remain_valid_ms`` is ignored, as by the firmware."""
        self.commander.relax_priority()

    # -- the high-level commander (port 8), returns the firmware's error code (0 = ok) ---------
    def hl_takeoff(
        self,
        t: float,
        height_m: float,
        duration_s: float,
        yaw_deg: float | None,
        relative: bool = False,
    ) -> int:
        """COMMAND_TAKEOFF_2 (``relative``: the height is above the current one)."""
        if self._hl_refused("takeoff", height_m, duration_s, yaw_deg):
            return EINVAL
        h = height_m + self.hl.pos.z if relative else height_m
        return self.hl.takeoff(t, h, _rad(yaw_deg), duration_s)

    def hl_land(
        self,
        t: float,
        height_m: float,
        duration_s: float,
        yaw_deg: float | None,
        relative: bool = False,
    ) -> int:
        if self._hl_refused("land", height_m, duration_s, yaw_deg):
            return EINVAL
        h = self.hl.pos.z - height_m if relative else height_m
        return self.hl.land(t, h, _rad(yaw_deg), duration_s)

    def hl_takeoff_with_velocity(
        self, t: float, height_m: float, relative: bool, yaw_deg: float | None, velocity_m_s: float
    ) -> int:
        if self._hl_refused("takeoff", height_m, velocity_m_s, yaw_deg):
            return EINVAL
        return self.hl.takeoff_with_velocity(t, height_m, relative, _rad(yaw_deg), velocity_m_s)

    def hl_land_with_velocity(
        self, t: float, height_m: float, relative: bool, yaw_deg: float | None, velocity_m_s: float
    ) -> int:
        if self._hl_refused("land", height_m, velocity_m_s, yaw_deg):
            return EINVAL
        return self.hl.land_with_velocity(t, height_m, relative, _rad(yaw_deg), velocity_m_s)

    def hl_go_to(
        self,
        t: float,
        x: float,
        y: float,
        z: float,
        yaw_deg: float,
        duration_s: float,
        relative: bool,
        linear: bool = False,
    ) -> int:
        if self._hl_refused("go to", x, y, z, yaw_deg, duration_s):
            return EINVAL
        return self.hl.go_to(t, Vec3(x, y, z), math.radians(yaw_deg), duration_s, relative, linear)

    def hl_stop(self, t: float) -> int:
        return self.hl.stop()

    def hl_spiral(
        self,
        t: float,
        angle_rad: float,
        radius0_m: float,
        radius_f_m: float,
        ascent_m: float,
        duration_s: float,
        sideways: bool = False,
        clockwise: bool = False,
    ) -> int:
        """COMMAND_SPIRAL: an arc of ``angle_rad`` from the last setpoint, the radius going
        from ``radius0_m`` to ``radius_f_m`` while climbing ``ascent_m``."""
        if self._hl_refused("spiral", angle_rad, radius0_m, radius_f_m, ascent_m, duration_s):
            return EINVAL
        return self.hl.spiral(
            t, angle_rad, radius0_m, radius_f_m, ascent_m, duration_s, sideways, clockwise
        )

    def hl_define_trajectory(
        self, trajectory_id: int, kind: int, offset: int, n_pieces: int
    ) -> int:
        return self.hl.define_trajectory(trajectory_id, kind, offset, n_pieces)

    def hl_start_trajectory(
        self,
        t: float,
        trajectory_id: int,
        time_scale: float,
        relative: bool,
        relative_yaw: bool,
        reversed_: bool,
    ) -> int:
        if self._hl_refused("start trajectory", time_scale):
            return EINVAL
        return self.hl.start_trajectory(
            t, trajectory_id, time_scale, relative, relative_yaw, reversed_
        )

    @property
    def trajectory_memory(self) -> bytearray:
        """The high-level commander's trajectory memory (4096 bytes), read and written
        through the memory subsystem (port 4)."""
        return self.hl.memory

    # -- localization (port 6) ------------------------------------------------------------------
    def extpos(self, t: float, x: float, y: float, z: float) -> None:
        """``extPositionHandler``: queue a position with ``locSrv.extPosStdDev``. A NaN or
        infinite coordinate is refused: the C would put it in the Kalman state for good."""
        if self.refuse_nonfinite("external position", (("x", x), ("y", y), ("z", z))):
            return
        self.ext_pos[:] = (x, y, z)
        self.ext_pose[:3] = (x, y, z)
        self.kalman.enqueue_position(x, y, z, self.ext_pos_std)
        self.ext_tick_ms = _ms(t)

    def extpose(
        self, t: float, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float
    ) -> None:
        """``extPoseHandler``: queue a pose with both std devs of ``locSrv`` (a NaN or
        infinite component is refused, as for :meth:`extpos`)."""
        if self.refuse_nonfinite("external pose", zip(("x", "y", "z", "qx", "qy", "qz", "qw"),
                                                      (x, y, z, qx, qy, qz, qw), strict=True)):
            return
        self.ext_pose[:] = (x, y, z, qx, qy, qz, qw)
        self.kalman.enqueue_pose((x, y, z), (qx, qy, qz, qw), self.ext_pos_std, self.ext_quat_std)
        self.ext_tick_ms = _ms(t)

    # -- supervisor (port 9, and the localization port's emergency stop) -------------------------
    def emergency_stop(self, t: float) -> None:
        self.supervisor.emergency_stop_requested = True

    def emergency_stop_watchdog(self, t: float) -> None:
        self.supervisor.emergency_stop_watchdog_ms = _ms(t)

    def arm(self, t: float, armed: bool) -> bool:
        """Request arming or disarming; returns whether the request was accepted."""
        return self.supervisor.request_arming(bool(armed))

    @property
    def is_armed(self) -> bool:
        """The second byte of the arm command's answer (``supervisorIsArmed``)."""
        return self.supervisor.is_arming_activated

    def recover(self, t: float) -> bool:
        """Recover from a crash (tumbled) state; returns whether it was accepted."""
        return self.supervisor.request_crash_recovery(True)

    @property
    def is_crashed(self) -> bool:
        return self.supervisor.is_crashed

    @property
    def supervisor_info(self) -> int:
        """The ``supervisor.info`` bits (can be armed, armed, auto-arm, can fly, flying,
        tumbled, locked, crashed, HL flying, HL trajectory finished, HL disabled)."""
        return self.supervisor.info

    # -- the platform's identity (port 13) -------------------------------------------------------
    @property
    def firmware_version(self) -> str:
        """``V_STAG`` as the version command sends it: the release this stack follows, then
        a note that it is the simulator (the string is free text: a build off a tag reads
        ``"2026.08 +2"``, so clients take the first word as the release)."""

        return f"{RELEASE} {SIMULATOR_NOTE}"

    # -- console (port 0) and variables (ports 2, 5) ----------------------------------------------
    def _print(self, text: str) -> None:
        self._console.append(text)

    def refuse_nonfinite(self, kind: str, named: Iterable[tuple[str, float | None]]) -> bool:
        """True when a value in ``named`` is NaN or infinite: the input of ``kind`` is then
        dropped, counted in :attr:`refused_inputs`, and explained on the console once."""
        bad = first_nonfinite(named)
        if bad is None:
            return False
        self.refused_inputs[kind] += 1
        self._tell(kind, f"nanoflie: refused a {kind}: {bad} is not finite (NaN or inf); "
                   "dropped, as every such input from now on\n")
        return True

    def _hl_refused(self, command: str, *values: float | None) -> bool:
        return self.refuse_nonfinite(f"high-level {command}",
                                     ((f"argument {i + 1}", v) for i, v in enumerate(values)))

    def _tell(self, key: str, text: str) -> None:
        """Console ``text`` the first time ``key`` comes up."""
        if key not in self._told:
            self._told.add(key)
            self._print(text)

    def take_console(self) -> str:
        """Console text printed since the last call (the banner first), to go out on port 0."""
        text = "".join(self._console)
        self._console.clear()
        return text

    def variables(self) -> tuple[list[FirmwareVariable], list[FirmwareVariable]]:
        """(log variables, params) the firmware declares, in TOC order."""

        return stack_variables(self)

    # -- the loop -------------------------------------------------------------------------------
    def tick(self, t: float) -> None:
        """One 500 Hz stabilizer tick, run by the onboard firmware once the gyro is
        calibrated (the firmware's loop waits for it).

        An exception inside the tick (a port bug, or an input no guard foresaw) is what a
        failed assert is on the vehicle: the loop stops the motors and clears the commander,
        the fault is counted in :attr:`faults` and told once per type on the console, and
        the next tick runs again, so the simulation and its server go on."""
        try:
            with np.errstate(all="ignore"):  # float32 overflow and NaN are silent, as in C
                self._tick(t)
        except Exception as exc:  # the simulated vehicle must never take the process down
            self._fault(t, exc)

    def _fault(self, t: float, exc: Exception) -> None:
        name = type(exc).__name__
        self.faults[name] += 1
        self._tell(f"fault {name}", f"nanoflie: firmware fault at t={t:.3f} s ({name}: "
                   f"{str(exc)[:120]}): motors stopped, setpoint cleared\n")
        self.motor_pwm = (0, 0, 0, 0)
        self.commander.clear()
        self.setpoint = Setpoint()

    def _tick(self, t: float) -> None:
        if not self.started:
            self.started = True
            self._print("STAB: Starting stabilizer loop\n")
        self.t = t
        self.step += 2
        step, now = self.step, _ms(t)
        self._switch_estimator(now)
        self.state = self._estimate(now, step)
        can_fly = self.supervisor.check_can_fly()
        self.hl.block(not can_fly)
        if can_fly:
            hl_sp = self.hl.get_setpoint(t, self.state, step)
            if self.hl.invalid_evaluations != self._hl_invalid_seen:
                self._hl_invalid_seen = self.hl.invalid_evaluations
                self._tell("hl invalid", "nanoflie: the high-level plan gave a non-finite "
                           f"{self.hl.last_invalid}; the plan was disabled\n")
            if hl_sp is not None:
                self.commander.set_setpoint(t, hl_sp, PRIORITY_HIGHLEVEL)
        sp = self.commander.get_setpoint(self.state)
        if not can_fly:
            sp = Setpoint()  # keep the commander fresh, fly nothing
        if step % 40 == 0:  # the supervisor's 25 Hz steps read the HL bits
            self.hl.update_info(t)
        self.supervisor.update(now, self.sensors, sp, step)
        sp = self.supervisor.override_setpoint(sp)
        self.setpoint = sp
        self.controller.update(self.control, sp, self.sensors, self.state, step)
        if self.supervisor.motors_allowed:
            self._control_motors()
        else:
            self.motor_pwm = (0, 0, 0, 0)

    def _estimate(self, now_ms: int, step: int) -> State:
        if self.estimator == ESTIMATOR_KALMAN:
            return self.kalman.step(now_ms, self.supervisor.is_flying)
        self.kalman.queue.clear()  # the complementary estimator drops what it does not use
        self.complementary.update(self.state, self.sensors, step)
        return self.state

    def _switch_estimator(self, now_ms: int) -> None:
        """``updateStateEstimatorAndControllerTypes`` for the estimator."""
        want = self.estimator_param or ESTIMATOR_COMPLEMENTARY
        if want == self.estimator or want not in ESTIMATOR_NAMES:
            return
        if want == ESTIMATOR_KALMAN:
            self.kalman.init(now_ms)
        else:
            self.complementary.init()
            self.state = State()
        self.estimator = want
        self._print(f"ESTIMATOR: Using {ESTIMATOR_NAMES[want]} ({want}) estimator\n")

    def _control_motors(self) -> None:
        """``controlMotors``: the legacy power distribution, the battery compensation the
        simulator's motors take (PWM scaled by 4.2 V over the battery voltage) and the cap."""
        uncapped = self._legacy(self.control)
        v = self.vbat
        if v > 2.0:
            req = tuple(to_int(m * 4.2 / v) for m in uncapped)
        else:
            req = uncapped
        self.motor_req = req
        self.motor_pwm, _ = self._cap(req, 0)

    def _hl_bits(self) -> int:
        return self.hl.info_bits

    def _reset_position_pids(self) -> None:
        """``positionControllerResetAllPID`` + filters, on entering altitude hold."""
        pos = self.controller.position
        pos.reset_all_pid(0.0, 0.0, 0.0)
        pos.reset_all_filters()

    # -- simulator hooks ---------------------------------------------------------------------
    def start_airborne(self) -> None:
        """Put the supervisor straight into flight (an environment that starts in the air):
        armed and flying, as if it had taken off before ``t = 0``."""

        sup = self.supervisor
        sup.state = SupState.FLYING
        sup.is_arming_activated = True
        sup.can_fly = sup.is_flying = True
        self.commander.priority = PRIORITY_LOWLEVEL
        self.rpyt.thrust_locked = False


def _ms(t: float) -> int:
    return int(round(t * 1000.0))


def _rad(yaw_deg: float | None) -> float | None:
    return None if yaw_deg is None else math.radians(yaw_deg)
