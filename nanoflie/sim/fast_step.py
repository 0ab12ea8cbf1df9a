"""The single vehicle's compiled path: firmware, aerodynamics and free flight in one call.

With ``world.physics: freeflight``, :meth:`SimCrazyflie.step_until
<nanoflie.sim.crazyflie.SimCrazyflie.step_until>` hands each host interval to
:class:`FastStepper`. One numba call (:func:`free_run`) then runs, per 2 ms physics step, what
the MuJoCo path runs in Python: the setpoints that have arrived go to the commander, the 500 Hz
firmware tick (:func:`~nanoflie.sim.onboard_tick.onboard_tick`), the 100 Hz aerodynamics,
battery and contact gate (:func:`~nanoflie.sim.airframe_kernels.aero_kernel`) and, while the
gate has the vehicle's contacts off, the physics step itself
(:func:`~nanoflie.sim.freeflight.freeflight_step`, ``mj_step`` without contacts to rounding).
The kernels are the vector env's, in its order, so a vehicle on this path follows the vector
env's ``physics="freeflight"`` rows.

The commander, the battery, the airframe and its contact gate keep their state in small float
arrays of their own (``Commander.s``, ``Battery.s``, ``Airframe.h`` and ``rt``), and the radio
its telemetry schedule (``Radio.schedule``): the call steps those in place, so nothing is
copied in or out. The telemetry due at a 100 Hz tick is recorded in the call (the values its
messages carry) and sent on the downlink after it returns, in the order the radio's own tick
sends it; nothing reads the downlink in between.

The call returns early to Python when it must:

- the contact gate has switched contacts on: that step's physics is ``mujoco.mj_step``;
- the IMU's block of normal draws runs out: :class:`~nanoflie.sim.sensors.imu.ImuNoise` draws
  the next one;
- the disturbance's block of draws runs out;
- the telemetry record is full (intervals of more than about 200 ms).

The disturbance steps in the call too, at each 100 Hz tick (the compiled step of
:class:`~nanoflie.sim.aero.Disturbance`, on the object's own arrays); when one of its blocks of
draws runs out the call returns and the object draws the next.

After a free step MuJoCo's derived data (body poses, contacts, ``qacc``) is stale; the stepping
itself needs none of it (the free step writes the gyro, accelerometer and body rotation the
next tick reads). :meth:`FastStepper.resync` recomputes it as ``mj_step`` leaves it
(``mj_forward`` at the state before the last step, the current state put back) on the first
read: :attr:`SimCrazyflie.data <nanoflie.sim.crazyflie.SimCrazyflie.data>`, :meth:`World.sync
<nanoflie.sim.world.World.sync>` (the renderers call it), or the MuJoCo path's next interval.

The path runs only for the compiled ``cf1_2014`` firmware (any command mode), calibrated, with
a contact gate, and no barometer telemetry; otherwise the interval takes the MuJoCo path.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import mujoco
import numpy as np

from nanoflie.core.jit import direct_entry
from nanoflie.core.messages import Attitude, ImuSample
from nanoflie.core.messages import Battery as BatteryMsg
from nanoflie.sim import airframe_kernels as ak
from nanoflie.sim.airframe_kernels import H_FLAGS
from nanoflie.sim.fast_kernels import (
    K_ATTITUDE,
    K_BARO,
    K_IMU,
    Q_CAP,
    S_DFLAGS,
    S_IMU,
    S_K,
    S_PHASE,
    S_QI,
    S_SIZE,
    S_TN,
    ST_DIST,
    ST_DONE,
    ST_LINK,
    ST_MUJOCO,
    ST_TEL,
    TEL_CAP,
    TEL_WIDTH,
    W_LAST_FREE,
    W_NCON,
    W_NFREE_ALL,
    W_Q,
    W_SIZE,
    W_TIME,
    free_run,
    swap_state,
    unchanged,
)
from nanoflie.sim.freeflight import freeflight_params
from nanoflie.sim.onboard import OnboardFirmware
from nanoflie.sim.onboard_tick import V_BIAS, V_VBAT

if TYPE_CHECKING:
    import mujoco

    from nanoflie.sim.airframe import Airframe
    from nanoflie.sim.onboard_cf2 import MocapBridge
    from nanoflie.sim.options import VehicleOptions
    from nanoflie.sim.power import Battery
    from nanoflie.sim.radio import Radio
    from nanoflie.sim.world import World


class SteppedVehicle(Protocol):
    """The parts of :class:`~nanoflie.sim.crazyflie.SimCrazyflie` the compiled interval steps
    in place (the vehicle is one; its private step count and MjData included: the stepper is
    the vehicle's own fast path, not a client of it)."""

    options: VehicleOptions
    world: World
    model: mujoco.MjModel
    dt: float
    firmware: OnboardFirmware
    airframe: Airframe
    radio: Radio
    battery: Battery
    mocap_bridge: MocapBridge | None
    baro_source: Any
    _data: mujoco.MjData
    _step: int

    @property
    def data(self) -> mujoco.MjData: ...

PHYSICS = ("mujoco", "freeflight")


def vehicle_constants(veh: SteppedVehicle) -> tuple[np.ndarray, np.ndarray]:
    """``opt`` and ``iopt`` (layouts ``OPT_*`` and ``I_*`` of :mod:`airframe_kernels`)."""
    from nanoflie.sim.power import resolve_motors

    m, vo, fw, af, w = veh.model, veh.options, veh.firmware, veh.airframe, veh.world
    prof = fw.profile
    dt = float(m.opt.timestep)
    mo = resolve_motors(vo.motors, vo.model)
    ao, do, bo = vo.aero, vo.disturbance, vo.battery
    co, fo = fw.commander.options, fw.fusion.options
    o = np.zeros(ak.OPT_SIZE)
    o[[ak.OPT_DT, ak.OPT_STAB_S, ak.OPT_SHUT_S]] = dt, co.stabilize_timeout_s, co.shutdown_timeout_s
    o[[ak.OPT_TWO_KP, ak.OPT_TWO_KI]] = fo.two_kp, fo.two_ki
    o[ak.OPT_FUS_DT], o[ak.OPT_ATT_DT] = 1.0 / prof.fusion_hz, 1.0 / prof.attitude_hz
    o[ak.OPT_RATE_DT], o[ak.OPT_AERO_DT] = 1.0 / prof.rate_hz, dt * af.aero_div
    o[[ak.OPT_DRAG_ON, ak.OPT_DRAG_XY, ak.OPT_DRAG_Z]] = ao.rotor_drag, ao.drag_k_xy, ao.drag_k_z
    o[ak.OPT_OMEGA_PWM], o[ak.OPT_OMEGA_OFF] = mo.omega_per_pwm, mo.omega_offset
    o[ak.OPT_BODY_C] = do.body_drag_n_per_m_s if do.enabled else 0.0
    o[ak.OPT_ARM], o[ak.OPT_ROTOR_DZ] = w.rotor_arm_m, w.rotor_height_offset
    o[[ak.OPT_GE_ON, ak.OPT_GE_R, ak.OPT_GE_MAX]] = (
        ao.ground_effect, ao.rotor_radius_m, ao.ground_effect_max_gain,
    )  # fmt: skip
    o[[ak.OPT_B_COEFF, ak.OPT_B_ELEC, ak.OPT_B_CAM]] = (
        bo.motor_power_coeff, bo.electronics_current_a, bo.camera_current_a,
    )  # fmt: skip
    o[ak.OPT_B_CAM_ON] = float(vo.camera_powered)
    o[[ak.OPT_B_CAP, ak.OPT_B_R, ak.OPT_B_DISCHARGE]] = (
        bo.capacity_mah, bo.internal_resistance_ohm, bo.discharge,
    )  # fmt: skip
    gate = af._contact_gate
    if gate is not None:
        o[ak.OPT_GATE_ON], o[ak.OPT_GATE_RADIUS] = float(gate.enabled), gate.radius_m
        o[ak.OPT_GATE_MARGIN], o[ak.OPT_GATE_SPEED] = gate.margin_m, gate.speed_margin_m_s
    i = np.zeros(ak.I_SIZE, dtype=np.int64)
    i[ak.I_RATE_DIV] = fw.rate_div
    i[ak.I_ATT_DIV] = round(prof.rate_hz / prof.attitude_hz) * fw.rate_div
    i[ak.I_FUS_DIV] = round(prof.rate_hz / prof.fusion_hz) * fw.rate_div
    i[ak.I_AERO_DIV], i[ak.I_CTRL0] = af.aero_div, af.ctrl_start
    i[ak.I_HAS_ACT] = int(m.na > 0)
    i[ak.I_ACT0] = int(m.actuator_actadr[af.ctrl_start]) if m.na else 0
    i[ak.I_FORCE_BODY], i[ak.I_BODY] = w.vehicle_force_body, w.vehicle_body
    i[ak.I_CONTACT_BIT] = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    i[ak.I_GYRO], i[ak.I_ACC] = w.gyro_adr, w.acc_adr
    return o, i


def _geometry(gate) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    rows = [
        np.ascontiguousarray(a, dtype=float).reshape(-1, 3)
        for a in (gate.plane_n, gate.plane_p, gate.box_lo, gate.box_hi)
    ]
    return (rows[0], rows[1]), (rows[2], rows[3])


class FastStepper:
    """The compiled path of one vehicle (see the module docstring)."""

    def __init__(self, veh: SteppedVehicle):
        self.veh = veh
        d, world, af = veh.data, veh.world, veh.airframe
        self.opt, self.iopt = vehicle_constants(veh)
        self.tables = ak.ocv_tables()
        gate = af._contact_gate
        self.gate = gate
        self.planes, self.boxes = _geometry(gate) if gate is not None else ((None,) * 2,) * 2
        qa, va = world.qpos_adr, world.qvel_adr
        self.q, self.v = d.qpos[qa : qa + 7], d.qvel[va : va + 6]
        self.xf, self.xm = d.xfrc_applied[world.vehicle_force_body], d.xmat[world.vehicle_body]
        self.act, self.ctrl, self.sens = d.act, d.ctrl, d.sensordata  # MjData's own buffers
        self.ist = np.zeros(S_SIZE, dtype=np.int64)
        self.w = np.zeros(W_SIZE)
        self.tbuf = np.zeros((TEL_CAP, TEL_WIDTH))
        # MuJoCo's derived data is not recomputed after a free step (resync_due): that waits for
        # the first read (``SimCrazyflie.data``, ``World.sync``); the stepping needs none of it.
        world.resync_hook = self.resync
        self._fixed: tuple | None = None  # free_run's arguments that never change
        self._head: tuple = ()
        # Every call passes the same kinds of argument (float64 and int64 arrays of fixed shapes,
        # Python ints): after the first, the compiled function is called directly.
        self._run = free_run
        self._static_ok: bool | None = None
        # The objects each interval reads or writes, bound once (none of them is ever replaced)
        fw, radio = veh.firmware, veh.radio
        self._fw, self._calibrator, self._imu = fw, fw.calibrator, fw.imu
        self._state, self._h, self._bat = af.state, af.h, af.battery.s
        self._dist = af.disturbance
        self._d, self._mopt = d, veh.model.opt
        self._upq, self._downlink, self._sched = radio.uplink._q, radio.downlink, radio.schedule

    def usable(self) -> bool:
        """Whether this interval can take the compiled path."""
        veh = self.veh
        if self._static_ok is None:
            self._static_ok = self._static_checks()
        return (
            self._static_ok
            and self._calibrator.bias is not None
            and not (veh.baro_source is not None and self._sched[K_BARO, 2])
            and len(self._upq) <= Q_CAP
        )

    def _static_checks(self) -> bool:
        """What holds for the vehicle's whole life: firmware, gate, no extpos, the sources."""
        veh = self.veh
        fw = veh.firmware
        sources = veh.radio._sources
        return bool(
            self.gate is not None
            and self.gate.enabled
            and type(fw) is OnboardFirmware
            and fw.compiled
            and veh.mocap_bridge is None
            and sources.get("attitude") == fw.attitude_message
            and sources.get("imu") == fw.imu_message
            and sources.get("battery") == veh.airframe.battery_message
        )

    def advance(self, n: int) -> None:
        """``n`` physics steps from the vehicle's current step."""
        fixed = self._fixed or self._prepare()
        veh = self.veh
        k0 = veh._step
        k_end = k0 + n
        qn = self._pack()
        imu, ist, w = self._imu, self.ist, self.w
        run = self._run
        status = run(*self._head, k0, k_end, qn, self._mopt.disableflags, imu.buf, imu.i, *fixed)
        while status != ST_DONE:
            if status == ST_MUJOCO:
                m, d = veh.model, veh._data
                m.opt.disableflags = int(ist[S_DFLAGS])
                d.time = float(w[W_TIME])
                mujoco.mj_step(m, d)
                w[W_TIME], w[W_NCON], w[W_LAST_FREE] = d.time, d.ncon, 0.0
                ist[S_K] += 1
                ist[S_PHASE] = 0
            elif status == ST_TEL:
                self._send_telemetry()
            elif status == ST_LINK:  # the downlink's draws ran out (after what is recorded)
                self._send_telemetry()
                self._downlink.refill()
            elif status == ST_DIST:
                self._dist._refill()
            else:  # ST_IMU: the IMU draws its next block, as ImuNoise.next_row does
                imu.next_row()
                imu.i -= 1
                ist[S_IMU] = imu.i
            status = run(*self._head, -1, k_end, 0, 0, imu.buf, 0, *fixed)
        self._unpack()
        if run is free_run:  # the first interval went through numba's dispatch (and its checks)
            self._run = direct_entry(free_run)

    def _prepare(self) -> tuple:
        """The arguments and objects every interval uses, bound once."""
        veh = self.veh
        world, fw, af = veh.world, veh.firmware, veh.airframe
        ffp = freeflight_params(
            veh.model, world.vehicle_body, list(world.thrust_actuators), cache=world.cache
        )
        ctl = fw.controller
        dist = af.disturbance
        self._head = (
            self.ist, self.w, fw.commander.s, veh.battery.s, af.h, af.rt, veh.radio.schedule,
            self.tbuf, self._downlink.s, self._downlink._noise, self._downlink._u, dist._s,
            dist._z, dist._u, np.zeros((1, 6)),
        )  # fmt: skip
        self._fixed = (
            af.state, fw.fusion.s, ctl.pid, ctl.gains, ctl.out, fw.imu.p, self.q, self.v,
            self.act, self.ctrl, self.xf, self.sens, self.xm, self.opt, self.iopt, ffp,
            self.tables, self.planes, self.boxes,
        )  # fmt: skip
        return self._fixed

    @property
    def steps_free(self) -> int:
        """Physics steps the free-flight step took (the rest: ``mj_step``)."""
        return int(self.w[W_NFREE_ALL])

    @property
    def resync_due(self) -> bool:
        """Whether MuJoCo's derived data waits for a resync (the last step was a free one)."""
        return self.w[W_LAST_FREE] != 0.0

    @resync_due.setter
    def resync_due(self, due: bool) -> None:
        self.w[W_LAST_FREE] = 1.0 if due else 0.0

    # -- the Python side in and out ---------------------------------------------------------
    def _pack(self) -> int:
        """The interval's inputs from the Python side; returns the setpoints queued."""
        fw, state, w = self._fw, self._state, self.w
        bias = self._calibrator.bias
        if bias is not fw._bias_seen:  # as OnboardFirmware.tick does
            state[V_BIAS : V_BIAS + 3] = bias
            fw._bias_seen = bias
        state[V_VBAT] = self._bat[ak.B_VBAT]  # step_until's sync_battery
        self._h[H_FLAGS] = fw.controller.mode_flags | fw._mode_flags
        self.iopt[ak.I_MOTORS] = fw.command_mode == "motors"
        d = self._d
        w[W_TIME] = d.time
        w[W_NCON] = 0 if w[W_LAST_FREE] else d.ncon
        q = self._upq
        e = W_Q
        for arrival, sp in q:
            w[e] = arrival
            w[e + 1] = sp.roll_deg
            w[e + 2] = sp.pitch_deg
            w[e + 3] = sp.yawrate_deg_s
            w[e + 4] = int(sp.thrust)
            e += 5
        return len(q)

    def _send_telemetry(self) -> None:
        """What the call recorded, queued on the downlink as the radio's sources and
        ``DelayLine.push`` would have queued it (the push's draws were made in the call)."""
        ist = self.ist
        n = int(ist[S_TN])
        if n == 0:
            return
        ist[S_TN] = 0
        queue = self._downlink._q
        rows = self.tbuf[:n].copy()  # the messages' arrays are views of this copy
        for i, (t, kind, a, b, c) in enumerate(rows[:, :5].tolist()):
            if kind == K_ATTITUDE:
                msg = Attitude(t, rows[i, 5:9], a, b, c)
            elif kind == K_IMU:
                msg = ImuSample(t, rows[i, 2:5], rows[i, 5:8])
            else:
                msg = BatteryMsg(t, a, b, c)
            queue.append((float(rows[i, 9]), msg))  # as DelayLine.push appends it

    def _unpack(self) -> None:
        ist = self.ist
        if ist[S_TN]:
            self._send_telemetry()
        flags = int(ist[S_DFLAGS])
        if flags != self._mopt.disableflags:
            self._mopt.disableflags = flags
        nq = int(ist[S_QI])
        if nq:
            q = self._upq
            for _ in range(nq):
                q.popleft()
        self._imu.i = int(ist[S_IMU])
        self._d.time = self.w[W_TIME]

    def resync(self) -> None:
        """MuJoCo's derived data as ``mj_step`` would have left it after the last free step:
        ``mj_forward`` at the state before that step, then the current state put back, and the
        gyro, accelerometer and body rotation the free step computed (what the next firmware
        tick reads). Skipped if the state was changed since (the changer recomputes it)."""
        if not self.resync_due:
            return
        self.resync_due = False
        veh = self.veh
        d = veh._data
        w = self.w
        if not unchanged(w, self.q, self.v, self.act, self.iopt):
            return
        t = d.time
        d.time = t - veh.dt
        swap_state(w, self.q, self.v, self.act, self.sens, self.xm, self.iopt, True)
        mujoco.mj_forward(veh.model, d)
        swap_state(w, self.q, self.v, self.act, self.sens, self.xm, self.iopt, False)
        d.time = t

    def mujoco_path(self) -> None:
        """Before the default path steps: the resync (its first tick reads MuJoCo's state)."""
        if self.resync_due:
            self.resync()
