"""The compiled control period of the vector env: actions in, physics substeps, for all N.

:func:`send_actions` does what :meth:`FlightEnv.step <nanoflie.envs.base.FlightEnv.step>` does
with each env's action before it advances the vehicle: the setpoint (or rate packet) goes onto
the uplink (:class:`~nanoflie.sim.link.DelayLine`: its delay from the row's uplink draws, its
order kept), or the PWMs are held for the ``motors`` level. :func:`substeps` then runs, per
row, what :meth:`SimCrazyflie.step_until <nanoflie.sim.crazyflie.SimCrazyflie.step_until>`
does before each ``mj_step``: packets that have arrived go to the commander, the 500 Hz
firmware tick, the 100 Hz aerodynamics, battery and contact gate
(:func:`~nanoflie.sim.airframe_kernels.aero_kernel`). With ``free`` set, a row whose contact
gate has switched its contacts off also takes the physics step here
(:func:`~nanoflie.sim.freeflight.freeflight_step`); otherwise it stops with its step pending,
for ``mujoco.batch`` to take.

The uplink queue of row i is the ring ``queue[i]`` (arrival time, roll, pitch, yaw rate,
thrust), ``q_head[i]`` its oldest entry and ``q_len[i]`` its length.
"""

from __future__ import annotations

import numpy as np

from nanoflie.core.jit import njit, njit_parallel, prange
from nanoflie.sim.airframe_kernels import (
    H_FLAGS,
    H_GATE_OFF,
    I_ACC,
    I_ACT0,
    I_AERO_DIV,
    I_ATT_DIV,
    I_CTRL0,
    I_FUS_DIV,
    I_GYRO,
    I_MOTORS,
    I_RATE_DIV,
    I_RECORD,
    OPT_ATT_DT,
    OPT_DT,
    OPT_FUS_DT,
    OPT_RATE_DT,
    OPT_TWO_KI,
    OPT_TWO_KP,
    aero_kernel,
    command_kernel,
    receive_kernel,
)
from nanoflie.sim.freeflight import freeflight_step
from nanoflie.sim.onboard_tick import TICK_ATTITUDE, TICK_FUSION, V_MOTOR_CMD, onboard_tick

# The action mapping's constants, in ``lim`` (see :mod:`nanoflie.envs.actions`).
L_ROLL, L_PITCH, L_YAWRATE, L_RATE, L_TMIN, L_TMAX, L_PWM_MAX = range(7)
L_LAT_MIN, L_LAT_MEAN, L_LAT_STD, L_LOSS, L_SIZE = range(7, 12)
LEVEL_SETPOINT, LEVEL_RATES, LEVEL_MOTORS = range(3)


@njit
def send_actions(
    live, k, a, level, lim, noise, u, u_pos, extra, last, queue, q_head, q_len, V, dt
) -> None:
    """Each live row's action at its current time ``k[i] * dt``."""
    qcap = queue.shape[1]
    for i in range(k.shape[0]):
        if not live[i]:
            continue
        ai = a[i]
        if level == LEVEL_MOTORS:
            half = 0.5 * lim[L_PWM_MAX]
            for j in range(4):
                V[i, V_MOTOR_CMD + j] = float(int(half * (ai[j] + 1.0)))
            continue
        thrust = int(lim[L_TMIN] + 0.5 * (ai[3] + 1.0) * (lim[L_TMAX] - lim[L_TMIN]))
        if level == LEVEL_SETPOINT:
            r, p, y = ai[0] * lim[L_ROLL], ai[1] * lim[L_PITCH], ai[2] * lim[L_YAWRATE]
        else:
            r, p = ai[0] * lim[L_RATE], ai[1] * lim[L_RATE]
            y = -(ai[2] * lim[L_YAWRATE])
        t = k[i] * dt
        j = u_pos[i]
        n, uu = noise[i, j], u[i, j]
        u_pos[i] = j + 1
        if uu < lim[L_LOSS]:
            continue
        delay = max(lim[L_LAT_MIN], lim[L_LAT_MEAN] + lim[L_LAT_STD] * n) + extra[i]
        arrival = max(t + delay, last[i])
        last[i] = arrival
        if q_len[i] >= qcap:
            raise RuntimeError("uplink queue full")
        e = queue[i, (q_head[i] + q_len[i]) % qcap]
        e[0], e[1], e[2], e[3], e[4] = arrival, r, p, y, thrust
        q_len[i] += 1


def _substeps(
    s_from, s_to, stop, free, k, fresh, queue, q_head, q_len, cmd, V, fus, pid, gains, out,
    imu_p, noise, n_pos, bat, h, dist, d_pos, qpos, qvel, act, ctrl, xfrc, dflags, sens_b,
    xmat_b, ncon_b, sens_l, xmat_l, ncon_l, rec, ffp, opt, iopt, tables, planes, boxes, fb, body,
) -> None:  # fmt: skip
    """Substeps ``s_from[i] .. s_to[i] - 1`` of each row (see the module docstring).

    ``stop[i]`` is set to the substep whose physics is left to MuJoCo, or ``s_to[i]`` (rows
    with nothing to run keep theirs).
    """
    dt = opt[OPT_DT]
    qcap = queue.shape[1]
    for i in prange(k.shape[0]):  # rows share nothing they write: any order, any thread
        if s_from[i] >= s_to[i]:
            continue
        sd = np.empty(sens_l.shape[1])
        xm = np.empty(9)
        stop[i] = s_to[i]
        for s in range(s_from[i], s_to[i]):
            kk = k[i]
            t = kk * dt
            c = cmd[i]
            while q_len[i] > 0 and queue[i, q_head[i], 0] <= t:
                e = queue[i, q_head[i]]
                receive_kernel(c, t, e[1], e[2], e[3], int(e[4]))
                q_head[i] = (q_head[i] + 1) % qcap
                q_len[i] -= 1
            vi = V[i]
            if fresh[i]:  # the derived fields of the last free-flight step (or the reset)
                sd[:] = sens_l[i]
                xm[:] = xmat_l[i]
                nc = ncon_l[i]
            else:
                sd[:] = sens_b[i]
                xm[:] = xmat_b[i, body]
                nc = ncon_b[i]
            if kk % iopt[I_RATE_DIV] == 0:
                flags = int(h[i, H_FLAGS])
                if kk % iopt[I_FUS_DIV] == 0:
                    flags |= TICK_FUSION
                if kk % iopt[I_ATT_DIV] == 0 and iopt[I_MOTORS] == 0:
                    flags |= TICK_ATTITUDE
                    command_kernel(c, t, vi, opt)
                onboard_tick(
                    sd, iopt[I_GYRO], iopt[I_ACC], noise[i, n_pos[i]], imu_p[i], vi, fus[i],
                    opt[OPT_TWO_KP], opt[OPT_TWO_KI], opt[OPT_FUS_DT], pid[i], gains[i], out[i],
                    opt[OPT_ATT_DT], opt[OPT_RATE_DT], ctrl[i], iopt[I_CTRL0], flags,
                )  # fmt: skip
                n_pos[i] += 1
            if kk % iopt[I_AERO_DIV] == 0:
                aero_kernel(
                    t, vi, h[i], bat[i], qpos[i], qvel[i], act[i], ctrl[i], xm, xfrc[i, fb], nc,
                    dist[i, d_pos[i]], dflags[i], opt, iopt, tables, planes, boxes,
                )  # fmt: skip
                d_pos[i] += 1
            if iopt[I_RECORD] != 0:
                rec[i, s, :] = qpos[i, :7]
            k[i] = kk + 1
            if not (free and h[i, H_GATE_OFF] != 0.0):
                fresh[i] = False
                stop[i] = s
                break
            freeflight_step(
                qpos[i], qvel[i], act[i], iopt[I_ACT0], ctrl[i], iopt[I_CTRL0], xfrc[i, fb], ffp[i],
                sens_l[i], iopt[I_GYRO], iopt[I_ACC], xmat_l[i],
            )  # fmt: skip
            ncon_l[i] = 0
            fresh[i] = True


#: One thread, and the same loop on :data:`~nanoflie.core.jit.THREADS` threads (for large batches).
substeps = njit(_substeps)
substeps_parallel = njit_parallel(_substeps)
