"""N vehicles on one MuJoCo model: their physics in a ``mujoco.batch.Batch``, their firmware,
airframe and radio state in arrays stepped by :func:`~nanoflie.envs.vector_step.substeps`.

Each episode starts from a single env's reset (:class:`~nanoflie.envs.base.FlightEnv`, on the
shared :class:`~nanoflie.envs.airborne.VehicleFactory` world): :meth:`VehicleBatch.load` then
copies that vehicle's MuJoCo state, its firmware and airframe state and its random streams'
positions into row ``i``. From there the row is stepped here; its random streams (IMU, disturbance,
uplink) are drawn in windows that give the values the vehicle would draw itself
(:mod:`~nanoflie.envs.vector_streams`). MuJoCo's batch is bit-identical to a loop of
``mj_step`` over one ``MjData`` per vehicle, so each row follows the single env bit for bit.

With ``physics="freeflight"`` a row whose contact gate has switched its contacts off takes
its physics step in :func:`~nanoflie.sim.freeflight.freeflight_step` instead (MuJoCo's step
without contacts, to rounding); near anything it could touch, MuJoCo steps it.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from nanoflie.core.jit import THREADS
from nanoflie.envs import vector_step as vs
from nanoflie.envs.vector_streams import DisturbanceWindows, ImuWindows, UplinkDraws
from nanoflie.sim import airframe_kernels as vk
from nanoflie.sim.freeflight import P_SIZE, freeflight_params
from nanoflie.sim.onboard_tick import TICK_MOTORS, TICK_RATES, V_BIAS, V_SCALE, V_SIZE

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_MODE_FLAGS = {"setpoint": 0, "rates": TICK_RATES, "motors": TICK_MOTORS}
# Model fields the factory's domain randomisation writes; per vehicle when they vary.
RANDOMISED_FIELDS = ("body_mass", "body_inertia", "body_subtreemass", "actuator_dynprm")


def ticks_in(k0: np.ndarray, n: np.ndarray, div: int) -> np.ndarray:
    """How many of the physics steps k0 .. k0 + n - 1 fall on a multiple of ``div``."""
    return np.where(n > 0, (k0 + n - 1) // div - (k0 - 1) // div, 0)


#: The vector env's physics: MuJoCo's batch for every step (the reference); the compiled
#: free-flight step away from contact (numba); the same on JAX (:mod:`nanoflie.sim.accel`).
PHYSICS = ("mujoco", "freeflight", "jax")

#: Batches of at least this many rows step them on several threads (below, a thread launch
#: costs more than it saves).
PARALLEL_MIN_ROWS = 32


class VehicleBatch:
    """The rows of N vehicles; built from the first vehicle reset on ``world``."""

    def __init__(
        self,
        world,
        n: int,
        vehicle,
        env_options,
        action_level: str,
        record: bool,
        randomised: bool,
        nthread: int = 0,
        physics: str = "mujoco",
    ):
        m = world.model
        self.world, self.n = world, n
        self.batch = b = mjbatch.Batch(m, n, nthread=nthread)
        self.nstate = mujoco.mj_stateSize(m, _STATE)
        if b.state.shape[1] != self.nstate:
            raise RuntimeError("mujoco.batch rows are not mjSTATE_INTEGRATION")
        qa, va = world.qpos_adr, world.qvel_adr
        self.qpos = b.bind("qpos")[:, qa : qa + 7]
        self.qvel = b.bind("qvel")[:, va : va + 6]
        self.act = b.bind("act") if m.na else np.zeros((n, 1))
        self.ctrl = b.bind("ctrl")
        self.xfrc = b.bind("xfrc_applied")
        self.sens_b = b.bind("sensordata")
        self.xmat_b = b.bind("xmat")
        self.ncon_b = b.bind("ncon").reshape(n)
        self.dflags = b.expand("opt.disableflags").reshape(n, 1)
        self.model_rows = {f: b.expand(f) for f in RANDOMISED_FIELDS} if randomised else {}
        self.sens_l = np.zeros((n, m.nsensordata))
        self.xmat_l = np.zeros((n, 9))
        self.ncon_l = np.zeros(n, dtype=self.ncon_b.dtype)
        self.fresh = np.zeros(n, dtype=bool)
        fw = vehicle.firmware
        ctl = fw.controller
        self.V = np.zeros((n, V_SIZE))
        self.fus = np.zeros((n,) + vehicle.fusion.s.shape)
        self.pid = np.zeros((n,) + ctl.pid.shape)
        self.gains = np.zeros((n,) + ctl.gains.shape)
        self.out = np.zeros((n,) + ctl.out.shape)
        self.imu_p = np.zeros((n,) + vehicle.imu.p.shape)
        self.cmd = np.zeros((n, 8))
        self.bat = np.zeros((n, 3))
        self.h = np.zeros((n, 6))
        self.k = np.zeros(n, dtype=np.int64)
        self.mode_flag = _MODE_FLAGS[action_level]
        self.record = record
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {physics!r}")
        self.free = physics != "mujoco"
        self._accel = None
        if physics == "jax":
            from nanoflie.sim.accel.substeps import JaxSubsteps

            self._accel = JaxSubsteps(self)
        self.ffp = np.zeros((n, P_SIZE))
        self._ff_checked = False
        self._constants(world, vehicle, env_options, action_level)
        self._streams(vehicle, env_options)
        self._buffers(int(round(1.0 / (env_options.control_hz * self.dt))) + 2)

    def _constants(self, world, veh, eo, action_level: str) -> None:
        from nanoflie.sim.power import resolve_motors

        m, vo = world.model, eo.vehicle
        fw, af = veh.firmware, veh.airframe
        prof = fw.profile
        self.dt = dt = float(m.opt.timestep)
        mo = resolve_motors(vo.motors, vo.model)
        ao, do, bo = vo.aero, vo.disturbance, vo.battery
        gate = getattr(af, "_contact_gate", None)
        o = np.zeros(vk.OPT_SIZE)
        co = veh.commander.options
        o[vk.OPT_DT], o[vk.OPT_STAB_S], o[vk.OPT_SHUT_S] = (
            dt,
            co.stabilize_timeout_s,
            co.shutdown_timeout_s,
        )
        fo = veh.fusion.options
        o[vk.OPT_TWO_KP], o[vk.OPT_TWO_KI] = fo.two_kp, fo.two_ki
        o[vk.OPT_FUS_DT] = 1.0 / prof.fusion_hz
        o[vk.OPT_ATT_DT] = 1.0 / prof.attitude_hz
        o[vk.OPT_RATE_DT] = 1.0 / prof.rate_hz
        o[vk.OPT_AERO_DT] = dt * af.aero_div
        o[vk.OPT_DRAG_ON], o[vk.OPT_DRAG_XY], o[vk.OPT_DRAG_Z] = (
            float(ao.rotor_drag),
            ao.drag_k_xy,
            ao.drag_k_z,
        )
        o[vk.OPT_OMEGA_PWM], o[vk.OPT_OMEGA_OFF] = mo.omega_per_pwm, mo.omega_offset
        o[vk.OPT_BODY_C] = do.body_drag_n_per_m_s if do.enabled else 0.0
        o[vk.OPT_ARM], o[vk.OPT_ROTOR_DZ] = world.rotor_arm_m, world.rotor_height_offset
        o[vk.OPT_GE_ON], o[vk.OPT_GE_R], o[vk.OPT_GE_MAX] = (
            float(ao.ground_effect),
            ao.rotor_radius_m,
            ao.ground_effect_max_gain,
        )
        o[vk.OPT_B_COEFF], o[vk.OPT_B_ELEC], o[vk.OPT_B_CAM] = (
            bo.motor_power_coeff,
            bo.electronics_current_a,
            bo.camera_current_a,
        )
        o[vk.OPT_B_CAM_ON] = float(vo.camera_powered)
        o[vk.OPT_B_CAP], o[vk.OPT_B_R], o[vk.OPT_B_DISCHARGE] = (
            bo.capacity_mah,
            bo.internal_resistance_ohm,
            float(bo.discharge),
        )
        self.gate_geometry = _gate_geometry(gate)
        if gate is not None:
            o[vk.OPT_GATE_ON] = float(gate.enabled)
            o[vk.OPT_GATE_MARGIN], o[vk.OPT_GATE_SPEED] = gate.margin_m, gate.speed_margin_m_s
            o[vk.OPT_GATE_RADIUS] = gate.radius_m
        self.opt = o
        i = np.zeros(vk.I_SIZE, dtype=np.int64)
        i[vk.I_RATE_DIV] = fw.rate_div
        i[vk.I_ATT_DIV] = round(prof.rate_hz / prof.attitude_hz) * fw.rate_div
        i[vk.I_FUS_DIV] = round(prof.rate_hz / prof.fusion_hz) * fw.rate_div
        i[vk.I_AERO_DIV] = af.aero_div
        i[vk.I_CTRL0] = af.ctrl_start
        i[vk.I_HAS_ACT] = int(m.na > 0)
        i[vk.I_ACT0] = int(m.actuator_actadr[af.ctrl_start]) if m.na else 0
        i[vk.I_FORCE_BODY], i[vk.I_BODY] = world.vehicle_force_body, world.vehicle_body
        i[vk.I_CONTACT_BIT] = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        i[vk.I_MOTORS] = int(action_level == "motors")
        i[vk.I_RECORD] = int(self.record)
        i[vk.I_GYRO], i[vk.I_ACC] = world.gyro_adr, world.acc_adr
        self.iopt = i
        self.tables = vk.ocv_tables()
        g = self.gate_geometry
        self.planes, self.boxes = (g[0], g[1]), (g[2], g[3])

    def _streams(self, veh, eo) -> None:
        n = self.n
        self.imu_w = ImuWindows(n, 640)
        self.dist_w = DisturbanceWindows(n, 256)
        self.up = UplinkDraws(n)
        self.queue = np.zeros((n, 16, 5))
        self.q_head = np.zeros(n, dtype=np.int64)
        self.q_len = np.zeros(n, dtype=np.int64)
        self.last = np.zeros(n)
        self.extra = np.zeros(n)
        lim, lo = eo.actions, veh.uplink.opts
        self.lim = np.zeros(vs.L_SIZE)
        self.lim[: vs.L_PWM_MAX + 1] = (
            lim.max_roll_deg,
            lim.max_pitch_deg,
            lim.max_yawrate_deg_s,
            lim.max_rate_deg_s,
            lim.thrust_min_pwm,
            lim.thrust_max_pwm,
            lim.motor_pwm_max,
        )
        self.lim[vs.L_LAT_MIN :] = lo.latency_min_s, lo.latency_mean_s, lo.latency_std_s, lo.loss

    def _buffers(self, steps: int) -> None:
        n = self.n
        self.max_steps = steps
        self.rec = np.zeros((n, steps + 1, 7))
        self.s_from = np.zeros(n, dtype=np.int64)
        self.s_to = np.zeros(n, dtype=np.int64)
        self.stop = np.zeros(n, dtype=np.int64)

    # -- a new episode in row i -------------------------------------------------------------
    def load(self, i: int, veh) -> None:
        """Row ``i`` from a vehicle just reset on the shared world (its MjData is current)."""
        w = self.world
        m, d = w.model, w.data
        st = np.empty(self.nstate)
        mujoco.mj_getState(m, d, st, _STATE)
        self.batch.state[i] = st
        for f, rows in self.model_rows.items():
            rows[i] = getattr(m, f)
        self.sens_l[i] = d.sensordata
        self.xmat_l[i] = d.xmat[w.vehicle_body]
        self.ncon_l[i] = d.ncon
        self.fresh[i] = True
        ctl = veh.firmware.controller
        self.V[i] = veh.airframe.state
        self.V[i, V_BIAS : V_BIAS + 3] = veh.calibrator.bias
        self.fus[i] = veh.fusion.s
        self.pid[i], self.gains[i], self.out[i] = ctl.pid, ctl.gains, ctl.out
        self.imu_p[i] = veh.imu.p
        self.cmd[i] = _commander_row(veh.commander)
        b = veh.battery
        self.bat[i] = (b.soc, b.vbat, b.current_a)
        self.V[i, vk.V_VBAT] = b.vbat  # step_until's sync_battery
        gate = getattr(veh.airframe, "_contact_gate", None)
        if not _same_geometry(_gate_geometry(gate), self.gate_geometry):
            raise RuntimeError("the contact gate's geometry differs between episodes")
        off = float(getattr(gate, "_off", False)) if gate is not None else 0.0
        recheck = float(getattr(gate, "_recheck_t", -1.0)) if gate is not None else -1.0
        self.h[i] = (
            veh.airframe.mass,
            ctl.mode_flags | self.mode_flag,
            self.V[i, V_SCALE],
            veh.max_contact_speed,
            off,
            recheck,
        )
        self.k[i] = 0
        self._load_streams(i, veh)
        if self.free:
            w = self.world
            acts = list(w.thrust_actuators)
            self.ffp[i] = freeflight_params(
                m, w.vehicle_body, acts, check=not self._ff_checked, cache=w.cache
            )
            self._ff_checked = True

    def _load_streams(self, i: int, veh) -> None:
        self.imu_w.load(i, veh.imu)
        self.dist_w.load(i, veh.disturbance)
        up = veh.uplink
        self.up.load(i, up)
        q = list(up._q)
        if len(q) > self.queue.shape[1]:
            raise RuntimeError("more packets in flight than the uplink ring holds")
        self.q_head[i], self.q_len[i] = 0, len(q)
        for j, (arrival, sp) in enumerate(q):
            self.queue[i, j] = (arrival, sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
        self.last[i], self.extra[i] = up._last_arrival, up.extra_latency_s

    def send(self, live: np.ndarray, a: np.ndarray, level: int) -> None:
        """Each live row's action at its current time (:func:`vector_step.send_actions`)."""
        if level != vs.LEVEL_MOTORS:
            self.up.ensure(np.flatnonzero(live))
        up = self.up
        vs.send_actions(
            live, self.k, a, level, self.lim, up.noise, up.u, up.pos, self.extra, self.last,
            self.queue, self.q_head, self.q_len, self.V, self.dt,
        )  # fmt: skip

    # -- one control period -----------------------------------------------------------------
    def advance(self, n: np.ndarray) -> None:
        """Run ``n[i]`` physics steps of every row (0: the row stays)."""
        if int(n.max()) > self.max_steps:
            self._buffers(int(n.max()))
        it = self.iopt
        self.imu_w.ensure(ticks_in(self.k, n, int(it[vk.I_RATE_DIV])))
        self.dist_w.ensure(ticks_in(self.k, n, int(it[vk.I_AERO_DIV])))
        n_max = int(n.max())
        self.s_from[:] = 0
        if self.free:  # each row as far as free flight takes it, in one call
            self.s_to[:] = n
            self.stop[:] = n
            self._substeps(True)
            s0 = int(self.stop.min())
        else:
            s0 = 0
        for s in range(s0, n_max):
            pending = (self.stop <= s) & (n > s) if self.free else None
            self.s_from[:] = s
            if self.free:  # rows whose step s is pending stay; the others run up to it
                self.s_to[:] = np.where((n > s) & (self.stop < s), s + 1, s)
            else:
                self.s_to[:] = np.where(n > s, s + 1, s)
            self._substeps(False)
            rows = np.flatnonzero(pending if self.free else n > s)
            if len(rows):
                self.batch.step(None if len(rows) == self.n else rows)
        if self.record:
            for i in np.flatnonzero(n > 0).tolist():
                self.rec[i, int(n[i])] = self.qpos[i]

    def ncon_now(self) -> np.ndarray:
        """Each row's contact count after its last physics step."""
        return np.where(self.fresh, self.ncon_l, self.ncon_b)

    def _substeps(self, free: bool) -> None:
        if free and self._accel is not None:  # physics="jax": the whole free call on JAX
            self._accel()
            return
        # Large batches spread the rows over numba's threads (each row's bits are the same).
        kernel = (
            vs.substeps_parallel if self.n >= PARALLEL_MIN_ROWS and THREADS > 1 else vs.substeps
        )
        kernel(
            self.s_from, self.s_to, self.stop, free, self.k, self.fresh, self.queue,
            self.q_head, self.q_len, self.cmd, self.V, self.fus, self.pid, self.gains, self.out,
            self.imu_p, self.imu_w.buf, self.imu_w.pos, self.bat, self.h, self.dist_w.buf,
            self.dist_w.pos, self.qpos, self.qvel, self.act, self.ctrl, self.xfrc, self.dflags,
            self.sens_b, self.xmat_b, self.ncon_b, self.sens_l, self.xmat_l, self.ncon_l,
            self.rec, self.ffp, self.opt, self.iopt, self.tables, self.planes, self.boxes,
            int(self.iopt[vk.I_FORCE_BODY]), int(self.iopt[vk.I_BODY]),
        )  # fmt: skip


def _commander_row(c) -> np.ndarray:
    """A commander's state as a ``cmd`` row (see :mod:`~nanoflie.sim.airframe_kernels`)."""
    last_t = getattr(c, "_last_t", None)
    roll, pitch, yaw, thrust = getattr(c, "_wire", (0.0, 0.0, 0.0, 0))
    wd = vk.WATCHDOG_STATES.index(c.watchdog_state)
    return np.array(
        [
            float(last_t is not None),
            last_t or 0.0,
            roll,
            pitch,
            yaw,
            thrust,
            float(c.thrust_locked),
            wd,
        ]
    )


def _gate_geometry(gate) -> tuple[np.ndarray, ...]:
    if gate is None:
        z = np.zeros((0, 3))
        return (z, z, z, z)
    return tuple(
        np.ascontiguousarray(a, dtype=float).reshape(-1, 3)
        for a in (gate.plane_n, gate.plane_p, gate.box_lo, gate.box_hi)
    )


def _same_geometry(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
