"""Compiled kernels of the airframe's 100 Hz tick and the commander, on arrays.

The arithmetic of the commander (:mod:`nanoflie.firmware.commander`), the battery
(:mod:`nanoflie.sim.power`), the ground effect and drag (:mod:`nanoflie.sim.aero`,
:mod:`nanoflie.sim.airframe`) and the contact gate (:mod:`nanoflie.sim.world`), written once more
operation for operation on float64 rows, so that a compiled loop gives the Python objects' bits.
Two compiled loops run them: the vector env's (:mod:`nanoflie.envs.vector_step`) and the single
vehicle's free-flight path (:mod:`nanoflie.sim.fast_step`); they live in the sim layer so that
the vehicle can run them without importing the envs.

Array layouts (one row per vehicle):

- ``cmd``: the commander: has a setpoint (0/1), its time, roll, wire pitch, yaw rate, thrust,
  thrust locked (0/1), watchdog (:data:`WATCHDOG_STATES` index).
- ``bat``: the battery: state of charge, voltage, current.
- ``h``: per-vehicle state: mass, base flags, ``thrust_scale``, max contact speed,
  gate off (0/1), gate recheck time.
- ``opt``: the constants (:data:`OPT_*`); ``iopt`` the integer ones (:data:`I_*`).
"""

from __future__ import annotations

import math

import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.jit import njit
from nanoflie.sim.onboard_tick import (
    V_CMD,
    V_PWM,
    V_RATIO,
    V_SCALE,
    V_THRUST,
    V_VBAT,
)

WATCHDOG_STATES = ("inactive", "active", "levelled", "shutdown")
C_HAS, C_T, C_ROLL, C_PITCH, C_YAW, C_THRUST, C_LOCK, C_WD = range(8)
B_SOC, B_VBAT, B_CUR = range(3)
H_MASS, H_FLAGS, H_SCALE, H_MAXCS, H_GATE_OFF, H_GATE_T = range(6)

# The shared constants, in ``opt``.
(
    OPT_DT,
    OPT_STAB_S,
    OPT_SHUT_S,
    OPT_TWO_KP,
    OPT_TWO_KI,
    OPT_FUS_DT,
    OPT_ATT_DT,
    OPT_RATE_DT,
    OPT_AERO_DT,
    OPT_DRAG_ON,
    OPT_DRAG_XY,
    OPT_DRAG_Z,
    OPT_OMEGA_PWM,
    OPT_OMEGA_OFF,
    OPT_BODY_C,
    OPT_ARM,
    OPT_ROTOR_DZ,
    OPT_GE_ON,
    OPT_GE_R,
    OPT_GE_MAX,
    OPT_B_COEFF,
    OPT_B_ELEC,
    OPT_B_CAM,
    OPT_B_CAM_ON,
    OPT_B_CAP,
    OPT_B_R,
    OPT_B_DISCHARGE,
    OPT_GATE_ON,
    OPT_GATE_MARGIN,
    OPT_GATE_SPEED,
    OPT_GATE_RADIUS,
    OPT_SIZE,
) = range(32)
# The shared integers, in ``iopt``.
(
    I_RATE_DIV,
    I_ATT_DIV,
    I_FUS_DIV,
    I_AERO_DIV,
    I_CTRL0,
    I_ACT0,
    I_HAS_ACT,
    I_FORCE_BODY,
    I_BODY,
    I_CONTACT_BIT,
    I_MOTORS,
    I_RECORD,
    I_GYRO,
    I_ACC,
    I_SIZE,
) = range(15)


def ocv_tables() -> tuple[np.ndarray, np.ndarray]:
    """The open-circuit voltage curve of :func:`nanoflie.sim.power.ocv`, as arrays."""
    from nanoflie.sim import power

    return np.array(power._OCV_SOC), np.array(power._OCV_V)


@njit
def ocv_kernel(soc: float, tab_soc: np.ndarray, tab_v: np.ndarray) -> float:
    """:func:`nanoflie.sim.power.ocv`."""
    if soc <= 0.0:
        return tab_v[0]
    n = tab_soc.shape[0]
    if soc >= 1.0:
        return tab_v[n - 1]
    for i in range(1, n):
        if soc <= tab_soc[i]:
            s0, s1 = tab_soc[i - 1], tab_soc[i]
            v0, v1 = tab_v[i - 1], tab_v[i]
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return tab_v[n - 1]


@njit
def battery_kernel(bat, rt, dt, opt, tab_soc, tab_v) -> float:
    """:meth:`nanoflie.sim.power.Battery.update` on the row ``bat``; returns the voltage."""
    p_motors = 0.0
    for j in range(4):
        f = rt[j]
        if f > 0.0:
            p_motors += opt[OPT_B_COEFF] * f * math.sqrt(f)
    v_prev = bat[B_VBAT] if bat[B_VBAT] >= 2.5 else 2.5
    current = opt[OPT_B_ELEC] + p_motors / v_prev
    if opt[OPT_B_CAM_ON] != 0.0:
        current += opt[OPT_B_CAM]
    bat[B_CUR] = current
    if opt[OPT_B_DISCHARGE] != 0.0:
        soc = bat[B_SOC] - current * dt / (opt[OPT_B_CAP] * 3.6)
        bat[B_SOC] = soc if soc > 0.0 else 0.0
    bat[B_VBAT] = ocv_kernel(bat[B_SOC], tab_soc, tab_v) - opt[OPT_B_R] * current
    return bat[B_VBAT]


@njit
def ground_effect_kernel(height_m: float, opt: np.ndarray) -> float:
    """:func:`nanoflie.sim.aero.ground_effect_gain`."""
    on = opt[OPT_GE_ON] != 0.0
    if not on or height_m <= 0.0:
        return opt[OPT_GE_MAX] if on else 1.0
    ratio = opt[OPT_GE_R] / (4.0 * height_m)
    denom = 1.0 - ratio * ratio
    if denom <= 1.0 / opt[OPT_GE_MAX]:
        return opt[OPT_GE_MAX]
    return 1.0 / denom


@njit
def receive_kernel(c, t, roll, pitch_user, yawrate, thrust) -> None:
    """:meth:`Commander.receive <nanoflie.firmware.commander.Commander.receive>`."""
    pitch_wire = -pitch_user
    for x in (roll, pitch_wire, yawrate):
        if not (x == x and abs(x) != math.inf):
            return
    thrust = thrust & 0xFFFF
    if c[C_LOCK] != 0.0 and thrust == 0:
        c[C_LOCK] = 0.0
    c[C_ROLL] = roll
    c[C_PITCH] = pitch_wire
    c[C_YAW] = yawrate
    c[C_THRUST] = thrust
    c[C_T] = t
    c[C_HAS] = 1.0


@njit
def command_kernel(c, t, v, opt) -> None:
    """:meth:`Commander.command` at ``t``, written into the firmware state ``v``."""
    roll = pitch = yaw = thrust = 0.0
    if c[C_HAS] == 0.0:
        c[C_WD] = 0.0
    elif t - c[C_T] > opt[OPT_SHUT_S]:
        c[C_WD] = 3.0
        c[C_LOCK] = 1.0
    else:
        roll, pitch, yaw = c[C_ROLL], c[C_PITCH], c[C_YAW]
        if t - c[C_T] > opt[OPT_STAB_S]:
            c[C_WD] = 2.0
            roll = pitch = yaw = 0.0
        else:
            c[C_WD] = 1.0
        thrust = c[C_THRUST]
        if c[C_LOCK] != 0.0 or thrust < 1000.0:
            thrust = 0.0
        elif thrust > 60000.0:
            thrust = 60000.0
        yaw = -yaw
    v[V_CMD] = roll
    v[V_CMD + 1] = pitch
    v[V_CMD + 2] = yaw
    v[V_THRUST] = thrust


@njit
def clearance_kernel(p, plane_n, plane_p, box_lo, box_hi) -> float:
    """:meth:`ContactGate.clearance <nanoflie.sim.world.ContactGate.clearance>`."""
    best = math.inf
    if plane_n.shape[0] > 0:
        lo = math.inf
        for j in range(plane_n.shape[0]):
            s = 0.0
            for a in range(3):
                s += plane_n[j, a] * (p[a] - plane_p[j, a])
            lo = min(lo, s)
        best = lo
    if box_lo.shape[0] > 0:
        lo = math.inf
        for j in range(box_lo.shape[0]):
            s = 0.0
            for a in range(3):
                g = max(max(box_lo[j, a] - p[a], p[a] - box_hi[j, a]), 0.0)
                s += g * g
            lo = min(lo, s)
        d = math.sqrt(lo)
        if d < best:
            best = d
    return best


@njit
def gate_kernel(h, dflags, t, p, speed, opt, iopt, planes, boxes) -> None:
    """:meth:`ContactGate.update`: switches the vehicle's contacts in ``dflags``."""
    if opt[OPT_GATE_ON] == 0.0 or t < h[H_GATE_T]:
        return
    free = clearance_kernel(p, planes[0], planes[1], boxes[0], boxes[1])
    free = free - opt[OPT_GATE_RADIUS] - opt[OPT_GATE_MARGIN]
    period = opt[OPT_AERO_DT]
    horizon = free / (speed + opt[OPT_GATE_SPEED]) - period
    bit = iopt[I_CONTACT_BIT]
    if horizon > 0.0:
        if h[H_GATE_OFF] == 0.0:
            dflags[0] |= bit
            h[H_GATE_OFF] = 1.0
        h[H_GATE_T] = t + (0.1 if 0.1 < horizon else horizon)
    else:
        if h[H_GATE_OFF] != 0.0:
            dflags[0] &= ~bit
            h[H_GATE_OFF] = 0.0
        h[H_GATE_T] = t


@njit
def aero_kernel(
    t,
    v,
    h,
    bat,
    qpos,
    qvel,
    act,
    ctrl,
    xmat,
    xfrc,
    ncon,
    dist,
    dflags,
    opt,
    iopt,
    tables,
    planes,
    boxes,
) -> None:
    """:meth:`Airframe.aero_tick <nanoflie.sim.airframe.Airframe.aero_tick>` for one vehicle.

    ``dist`` is the disturbance after its step (wind x y z, torque x y z); ``xmat`` the force
    body's rotation, one substep behind, as ``mj_step`` leaves it.
    """
    rt = np.empty(4)
    src = act if iopt[I_HAS_ACT] != 0 else ctrl
    k0 = iopt[I_ACT0] if iopt[I_HAS_ACT] != 0 else iopt[I_CTRL0]
    for j in range(4):
        rt[j] = src[k0 + j]
    v[V_RATIO] = (((rt[0] + rt[1]) + rt[2]) + rt[3]) / (h[H_MASS] * GRAVITY_M_S2)
    vx, vy, vz = qvel[0], qvel[1], qvel[2]
    _drag(v, xmat, vx - dist[0], vy - dist[1], vz - dist[2], dist, xfrc, opt)
    z = qpos[2] - opt[OPT_ROTOR_DZ]
    v[V_SCALE] = h[H_SCALE] * ground_effect_kernel(z, opt)
    v[V_VBAT] = battery_kernel(bat, rt, opt[OPT_AERO_DT], opt, tables[0], tables[1])
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    gate_kernel(h, dflags, t, qpos, speed, opt, iopt, planes, boxes)
    if ncon > 0 and speed > h[H_MAXCS] and t > 0.5:
        h[H_MAXCS] = speed


@njit
def _drag(v, R, rx, ry, rz, dist, xfrc, opt) -> None:
    """:meth:`Airframe._apply_drag`: rotor and airframe drag plus the disturbance torque."""
    bx = R[0] * rx + R[3] * ry + R[6] * rz
    by = R[1] * rx + R[4] * ry + R[7] * rz
    bz = R[2] * rx + R[5] * ry + R[8] * rz
    fx = fy = fz = 0.0
    if opt[OPT_DRAG_ON] != 0.0:
        omega_sum = 0.0
        for i in range(4):
            p = int(v[V_PWM + i])
            if p > 0:
                omega_sum += opt[OPT_OMEGA_PWM] * p + opt[OPT_OMEGA_OFF]
        fx = -opt[OPT_DRAG_XY] * omega_sum * bx
        fy = -opt[OPT_DRAG_XY] * omega_sum * by
        fz = -opt[OPT_DRAG_Z] * omega_sum * bz
    hh = opt[OPT_ARM]
    tx, ty, tz = dist[3], dist[4], dist[5]
    tx -= hh * fy
    ty += hh * fx
    c = opt[OPT_BODY_C]
    xfrc[0] = R[0] * fx + R[1] * fy + R[2] * fz - c * rx
    xfrc[1] = R[3] * fx + R[4] * fy + R[5] * fz - c * ry
    xfrc[2] = R[6] * fx + R[7] * fy + R[8] * fz - c * rz
    xfrc[3] = R[0] * tx + R[1] * ty + R[2] * tz
    xfrc[4] = R[3] * tx + R[4] * ty + R[5] * tz
    xfrc[5] = R[6] * tx + R[7] * ty + R[8] * tz
