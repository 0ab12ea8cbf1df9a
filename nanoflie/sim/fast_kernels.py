"""The compiled loop of the single vehicle's free-flight path (:mod:`nanoflie.sim.fast_step`).

:func:`free_run` steps one host interval: per 2 ms physics step the setpoints that have
arrived, the firmware tick, the 100 Hz aerodynamics, battery and contact gate, the telemetry
that is due, and the free-flight physics step while the gate has the contacts off. It returns
early (an ``ST_*`` code) where Python must act. The helpers at the end keep and restore the
state around the resync of MuJoCo's derived data.

Arguments of :func:`free_run`: ``ist`` and ``w`` the path's own integer and float state
(``S_*``, ``W_*``); ``c``, ``bat``, ``h``, ``rt`` the commander's, battery's and airframe's
state arrays and the rotor thrusts; ``sched`` the radio's telemetry schedule and ``tbuf`` the
telemetry recorded; ``ls``, ``lnoise``, ``lu`` the downlink's state and draws
(:class:`~nanoflie.sim.link.DelayLine`); ``ds``, ``dz``, ``du`` the disturbance's state,
normals and uniforms (:class:`~nanoflie.sim.aero.Disturbance`), stepped into ``drow``;
``start`` >= 0 begins an interval at that step with ``qn`` setpoints queued in ``w``, the IMU
at row ``imu_i`` of ``imu_buf`` and the model's disable flags ``dflags`` (else the call resumes
the interval); then the firmware's arrays, the vehicle's qpos (7) and qvel (6), MuJoCo's
``act``, ``ctrl``, applied wrench ``xf``, ``sensordata`` and body rotation ``xm``, and the
constants.
"""

from __future__ import annotations

from nanoflie.core.constants import DEG_PER_RAD, GRAVITY_M_S2
from nanoflie.core.jit import njit
from nanoflie.sim import airframe_kernels as ak
from nanoflie.sim.aero import disturbance_ahead
from nanoflie.sim.airframe_kernels import (
    H_FLAGS,
    H_GATE_OFF,
    aero_kernel,
    command_kernel,
    receive_kernel,
)
from nanoflie.sim.freeflight import freeflight_step
from nanoflie.sim.link import L_EXTRA, L_I, L_LAST, L_LOSS, L_LOST, L_MEAN, L_MIN, L_SENT, L_STD
from nanoflie.sim.onboard_tick import (
    TICK_ATTITUDE,
    TICK_FUSION,
    V_ACC,
    V_EULER,
    V_GYRO,
    onboard_tick,
)

# Why free_run returned.
ST_DONE, ST_MUJOCO, ST_TEL, ST_IMU, ST_DIST, ST_LINK = range(6)
# The integer state ``ist``: step, phase within it, uplink entries read and held, IMU row,
# the model's disable flags, telemetry rows recorded, the telemetry kinds
# already sent at this tick (bits; a tick the link's draws interrupted resumes after them).
S_K, S_PHASE, S_QI, S_QN, S_IMU, S_DFLAGS, S_TN, S_TDONE, S_SIZE = range(9)
# The float state ``w`` (the commander, battery, airframe and gate state are the objects' own
# arrays): the state before the last free step (qpos 7, qvel 6, act 4) and whether the last
# step was free, MuJoCo's time, the contact count, (20 unused), the gyro,
# accelerometer and rotation kept over the resync (15), the state after the last free step
# (17), the uplink queue (arrival, roll, pitch, yaw rate, thrust).
W_PREV, W_LAST_FREE, W_TIME, W_NCON, W_SAVE, W_POST = 0, 17, 18, 19, 21, 36
W_NFREE_ALL = 53  # the free steps taken in all intervals
W_Q, Q_CAP = 64, 16
W_SIZE = W_Q + 5 * Q_CAP
# Telemetry recorded in the call (rows: time, kind, 7 values, arrival), queued when it returns.
TEL_CAP, TEL_WIDTH = 64, 10
TEL_OK, TEL_FULL, TEL_DRAWS = range(3)
K_ATTITUDE, K_IMU, K_BARO, K_BATTERY = range(4)  # nanoflie.sim.radio.TELEMETRY_KINDS


@njit
def free_run(
    ist, w, c, bat, h, rt, sched, tbuf, ls, lnoise, lu, ds, dz, du, drow, start, k_end, qn,
    dflags, imu_buf,
    imu_i, V, fus, pid, gains, out, imu_p, q, v, act, ctrl, xf, sens, xm, opt, iopt, ffp, tables,
    planes, boxes,
) -> int:  # fmt: skip
    """Steps ``ist[S_K]`` .. ``k_end - 1`` from phase ``ist[S_PHASE]``; returns an ``ST_*``
    (the arguments are in the module docstring). Phases of a step: 0 uplink, 1 firmware tick,
    2 the 100 Hz tick, 3 telemetry, 4 physics."""
    if start >= 0:
        ist[S_K], ist[S_PHASE], ist[S_QI], ist[S_QN] = start, 0, 0, qn
        ist[S_IMU], ist[S_DFLAGS], ist[S_TN], ist[S_TDONE] = imu_i, dflags, 0, 0
    dt = opt[ak.OPT_DT]
    dfl = ist[S_DFLAGS : S_DFLAGS + 1]
    ga, aa, c0, a0 = iopt[ak.I_GYRO], iopt[ak.I_ACC], iopt[ak.I_CTRL0], iopt[ak.I_ACT0]
    k, phase = ist[S_K], ist[S_PHASE]
    status = ST_DONE
    while k < k_end:
        t = k * dt
        if phase == 0:
            _receive(t, w, c, ist)
            phase = 1
        if phase == 1:
            if k % iopt[ak.I_RATE_DIV] == 0:
                if ist[S_IMU] >= imu_buf.shape[0]:
                    status = ST_IMU
                    break
                _tick(k, t, c, h, V, fus, pid, gains, out, imu_buf[ist[S_IMU]], imu_p, sens,
                      ctrl, opt, iopt)  # fmt: skip
                ist[S_IMU] += 1
            phase = 2
        aero = k % iopt[ak.I_AERO_DIV] == 0
        if phase == 2:
            if aero:
                if disturbance_ahead(ds, dz, du, drow, 0) == 0:
                    status = ST_DIST  # a block of draws ran out: Python draws the next one
                    break
                _rotor_thrusts(rt, act, ctrl, iopt)
                aero_kernel(
                    t, V, h, bat, q, v, act, ctrl, xm, xf, int(w[W_NCON]), drow[0], dfl, opt,
                    iopt, tables, planes, boxes,
                )  # fmt: skip
            phase = 3
        if phase == 3:
            if aero:
                tel = _telemetry(t, sched, tbuf, ist, V, fus, bat, ls, lnoise, lu)
                if tel != TEL_OK:  # no room, or no draws left: Python acts, then this resumes
                    status = ST_TEL if tel == TEL_FULL else ST_LINK
                    break
            phase = 4
        if h[H_GATE_OFF] == 0.0:
            status = ST_MUJOCO
            break
        _free_step(w, q, v, act, a0, ctrl, c0, xf, ffp, sens, ga, aa, xm, dt)
        k += 1
        phase = 0
    ist[S_K], ist[S_PHASE] = k, phase
    return status


@njit
def _receive(t, w, c, ist) -> None:
    """The queued setpoints that have arrived by ``t``, to the commander."""
    while ist[S_QI] < ist[S_QN] and w[W_Q + 5 * ist[S_QI]] <= t:
        e = W_Q + 5 * ist[S_QI]
        receive_kernel(c, t, w[e + 1], w[e + 2], w[e + 3], int(w[e + 4]))
        ist[S_QI] += 1


@njit
def _rotor_thrusts(rt, act, ctrl, iopt) -> None:
    """The rotor thrusts the 100 Hz tick reads: the motor lag's state, else the command."""
    src, s0 = (act, iopt[ak.I_ACT0]) if iopt[ak.I_HAS_ACT] != 0 else (ctrl, iopt[ak.I_CTRL0])
    for j in range(4):
        rt[j] = src[s0 + j]


@njit
def _tick(k, t, c, h, V, fus, pid, gains, out, noise, imu_p, sens, ctrl, opt, iopt) -> None:
    """The firmware's tick at step ``k``: the commander at the attitude rate, then the rest."""
    flags = int(h[H_FLAGS])
    if k % iopt[ak.I_FUS_DIV] == 0:
        flags |= TICK_FUSION
    if k % iopt[ak.I_ATT_DIV] == 0 and iopt[ak.I_MOTORS] == 0:
        flags |= TICK_ATTITUDE
        command_kernel(c, t, V, opt)
    onboard_tick(
        sens, iopt[ak.I_GYRO], iopt[ak.I_ACC], noise, imu_p, V, fus, opt[ak.OPT_TWO_KP],
        opt[ak.OPT_TWO_KI], opt[ak.OPT_FUS_DT], pid, gains, out, opt[ak.OPT_ATT_DT],
        opt[ak.OPT_RATE_DT], ctrl, iopt[ak.I_CTRL0], flags,
    )  # fmt: skip


@njit
def _telemetry(t, sched, tbuf, ist, V, fus, bat, ls, lnoise, lu) -> int:
    """:meth:`Radio.telemetry_tick <nanoflie.sim.radio.Radio.telemetry_tick>` at ``t``: each
    due kind's values recorded in ``tbuf`` with the arrival :meth:`DelayLine.push
    <nanoflie.sim.link.DelayLine.push>` would give it (a lost one is counted, not recorded).

    Returns ``TEL_OK``; ``TEL_FULL`` (nothing done) if the record has no room for the tick, or
    ``TEL_DRAWS`` when the downlink's draws run out: the kinds done so far are done, and the
    call resumes with the others once the link has drawn its next block.
    """
    n, done = ist[S_TN], ist[S_TDONE]
    sends = 0
    for i in range(sched.shape[0]):
        if sched[i, 2] != 0.0 and t >= sched[i, 0] and i != K_BARO and not done & (1 << i):
            sends += 1
    if n + sends > tbuf.shape[0]:
        return TEL_FULL
    for i in range(sched.shape[0]):
        if sched[i, 2] == 0.0 or t < sched[i, 0] or done & (1 << i):
            continue
        if i != K_BARO and ls[L_I] >= lnoise.shape[0]:
            ist[S_TN], ist[S_TDONE] = n, done
            return TEL_DRAWS
        done |= 1 << i
        sched[i, 0] = sched[i, 0] + sched[i, 1]
        if i == K_BARO:  # no barometer on this path: its source sends nothing
            continue
        j = int(ls[L_I])
        ls[L_I] = j + 1
        ls[L_SENT] += 1.0
        if lu[j] < ls[L_LOSS]:
            ls[L_LOST] += 1.0
            continue
        delay = max(ls[L_MIN], ls[L_MEAN] + ls[L_STD] * lnoise[j]) + ls[L_EXTRA]
        arrival = max(t + delay, ls[L_LAST])
        ls[L_LAST] = arrival
        r = tbuf[n]
        r[0], r[1], r[9] = t, i, arrival
        if i == K_ATTITUDE:
            r[2:5] = V[V_EULER : V_EULER + 3]
            r[5:9] = fus[0:4]
        elif i == K_IMU:  # as ImuSample carries them: rad/s and m/s^2
            for m in range(3):
                r[2 + m] = V[V_GYRO + m] / DEG_PER_RAD
                r[5 + m] = V[V_ACC + m] * GRAVITY_M_S2
        else:
            r[2], r[3], r[4] = bat[ak.B_VBAT], bat[ak.B_SOC], bat[ak.B_CUR]
        n += 1
    ist[S_TN], ist[S_TDONE] = n, 0
    return TEL_OK


@njit
def _free_step(w, q, v, act, a0, ctrl, c0, xf, ffp, sens, ga, aa, xm, dt) -> None:
    """One free-flight physics step, the state before it kept for the resync."""
    p = W_PREV
    w[p : p + 7] = q
    w[p + 7 : p + 13] = v
    for j in range(4):
        w[p + 13 + j] = act[a0 + j] if act.shape[0] > a0 + j else 0.0
    freeflight_step(q, v, act, a0, ctrl, c0, xf, ffp, sens, ga, aa, xm)
    p = W_POST
    w[p : p + 7] = q
    w[p + 7 : p + 13] = v
    for j in range(4):
        w[p + 13 + j] = act[a0 + j] if act.shape[0] > a0 + j else 0.0
    w[W_NCON] = 0.0
    w[W_LAST_FREE] = 1.0
    w[W_TIME] += dt
    w[W_NFREE_ALL] += 1.0


@njit
def unchanged(w, q, v, act, iopt) -> bool:
    """Whether the vehicle's state is still what the last free step left."""
    p, a0 = W_POST, iopt[ak.I_ACT0]
    for j in range(7):
        if q[j] != w[p + j]:
            return False
    for j in range(6):
        if v[j] != w[p + 7 + j]:
            return False
    for j in range(4):
        if act.shape[0] > a0 + j and act[a0 + j] != w[p + 13 + j]:
            return False
    return True


@njit
def swap_state(w, q, v, act, sens, xm, iopt, before) -> None:
    """The state before the last free step and the current one change places; ``before``:
    the free step's gyro, accelerometer and rotation are kept, else put back."""
    p, a0 = W_PREV, iopt[ak.I_ACT0]
    for j in range(7):
        q[j], w[p + j] = w[p + j], q[j]
    for j in range(6):
        v[j], w[p + 7 + j] = w[p + 7 + j], v[j]
    for j in range(4):
        act[a0 + j], w[p + 13 + j] = w[p + 13 + j], act[a0 + j]
    keep_derived(w, sens, xm, iopt, before)


@njit
def keep_derived(w, sens, xm, iopt, save) -> None:
    """The gyro, accelerometer and rotation of the last free step, kept (or put back)."""
    ga, aa, s = iopt[ak.I_GYRO], iopt[ak.I_ACC], W_SAVE
    for j in range(3):
        if save:
            w[s + j], w[s + 3 + j] = sens[ga + j], sens[aa + j]
        else:
            sens[ga + j], sens[aa + j] = w[s + j], w[s + 3 + j]
    for j in range(9):
        if save:
            w[s + 6 + j] = xm[j]
        else:
            xm[j] = w[s + 6 + j]
