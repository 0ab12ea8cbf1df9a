"""JAX twins of the airframe's compiled kernels (:mod:`nanoflie.sim.airframe_kernels`).

The commander's packet arrival and command, and the 100 Hz airframe tick (rotor and airframe
drag, ground effect, battery, contact gate), as pure functions of one vehicle's rows. Each
takes the numba kernel's arguments, one row per array, and returns the arrays that kernel
writes, as new arrays; the layouts (``C_*``, ``B_*``, ``H_*``, ``OPT_*``, ``I_*`` and the shared
state's ``V_*``) are the numba module's. Branches become selects, the loops over rotors, planes
and boxes become array operations summed in the same order, so the results agree with numba's
to rounding (XLA's square root and division are IEEE ones: mostly bit for bit).

``iopt`` is the batch's integer constants (a tuple or a numpy array of ints): its entries pick
array elements, so they must be known when the function is traced. ``planes`` and ``boxes`` are
the contact gate's geometry, ``(normals, points)`` and ``(low corners, high corners)``, each
``(k, 3)`` with ``k`` fixed for the batch (0: none of that kind).
"""

from __future__ import annotations

import jax.numpy as jnp

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.sim.airframe_kernels import (
    B_CUR,
    B_SOC,
    B_VBAT,
    C_HAS,
    C_LOCK,
    C_PITCH,
    C_ROLL,
    C_T,
    C_THRUST,
    C_WD,
    C_YAW,
    H_GATE_OFF,
    H_GATE_T,
    H_MASS,
    H_MAXCS,
    H_SCALE,
    I_ACT0,
    I_CONTACT_BIT,
    I_CTRL0,
    I_HAS_ACT,
    OPT_AERO_DT,
    OPT_ARM,
    OPT_B_CAM,
    OPT_B_CAM_ON,
    OPT_B_CAP,
    OPT_B_COEFF,
    OPT_B_DISCHARGE,
    OPT_B_ELEC,
    OPT_B_R,
    OPT_BODY_C,
    OPT_DRAG_ON,
    OPT_DRAG_XY,
    OPT_DRAG_Z,
    OPT_GATE_MARGIN,
    OPT_GATE_ON,
    OPT_GATE_RADIUS,
    OPT_GATE_SPEED,
    OPT_GE_MAX,
    OPT_GE_ON,
    OPT_GE_R,
    OPT_OMEGA_OFF,
    OPT_OMEGA_PWM,
    OPT_ROTOR_DZ,
    OPT_SHUT_S,
    OPT_STAB_S,
)
from nanoflie.sim.onboard_tick import V_CMD, V_PWM, V_RATIO, V_SCALE, V_THRUST, V_VBAT


def ocv_kernel(soc, tab_soc, tab_v):
    """The open-circuit voltage at ``soc``: the table's curve, linear between its points."""
    tab_soc, tab_v = jnp.asarray(tab_soc), jnp.asarray(tab_v)
    n = tab_soc.shape[0]
    inside = tab_v[n - 1]
    if n > 1:  # the first point at or above soc, as the kernel's loop finds it
        hit = soc <= tab_soc[1:]
        i = jnp.argmax(hit) + 1
        s0, s1 = tab_soc[i - 1], tab_soc[i]
        v0, v1 = tab_v[i - 1], tab_v[i]
        lerp = v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
        inside = jnp.where(jnp.any(hit), lerp, tab_v[n - 1])
    return jnp.where(soc <= 0.0, tab_v[0], jnp.where(soc >= 1.0, tab_v[n - 1], inside))


def battery_kernel(bat, rt, dt, opt, tab_soc, tab_v):
    """The battery's update over ``dt`` with rotor thrusts ``rt``; returns ``(bat, vbat)``."""
    p_motors = 0.0
    for j in range(4):
        f = rt[j]
        root = jnp.sqrt(jnp.where(f > 0.0, f, 0.0))
        p_motors = jnp.where(f > 0.0, p_motors + opt[OPT_B_COEFF] * f * root, p_motors)
    v_prev = jnp.where(bat[B_VBAT] >= 2.5, bat[B_VBAT], 2.5)
    current = opt[OPT_B_ELEC] + p_motors / v_prev
    current = jnp.where(opt[OPT_B_CAM_ON] != 0.0, current + opt[OPT_B_CAM], current)
    soc = bat[B_SOC] - current * dt / (opt[OPT_B_CAP] * 3.6)
    soc = jnp.where(soc > 0.0, soc, 0.0)
    soc = jnp.where(opt[OPT_B_DISCHARGE] != 0.0, soc, bat[B_SOC])
    vbat = ocv_kernel(soc, tab_soc, tab_v) - opt[OPT_B_R] * current
    bat = bat.at[B_CUR].set(current).at[B_SOC].set(soc).at[B_VBAT].set(vbat)
    return bat, vbat


def ground_effect_kernel(height_m, opt):
    """The ground effect's thrust gain at ``height_m`` above the floor (1 when it is off)."""
    on = opt[OPT_GE_ON] != 0.0
    ratio = opt[OPT_GE_R] / (4.0 * height_m)
    denom = 1.0 - ratio * ratio
    gain = jnp.where(denom <= 1.0 / opt[OPT_GE_MAX], opt[OPT_GE_MAX], 1.0 / denom)
    low = jnp.where(on, opt[OPT_GE_MAX], 1.0)
    return jnp.where(jnp.logical_not(on) | (height_m <= 0.0), low, gain)


def receive_kernel(c, t, roll, pitch_user, yawrate, thrust):
    """A setpoint packet arriving at ``t``; returns ``c``.

    ``thrust`` is the packet's integer thrust (a float is truncated toward zero, as ``int``
    does). A packet with a non-finite angle or rate leaves ``c`` as it was.
    """
    thrust = jnp.asarray(thrust)
    if jnp.issubdtype(thrust.dtype, jnp.floating):
        thrust = jnp.trunc(thrust).astype(jnp.int64)
    pitch_wire = -pitch_user
    ok = jnp.isfinite(roll) & jnp.isfinite(pitch_wire) & jnp.isfinite(yawrate)
    thrust = thrust & 0xFFFF
    lock = jnp.where((c[C_LOCK] != 0.0) & (thrust == 0), 0.0, c[C_LOCK])
    new = (
        c.at[C_LOCK].set(lock)
        .at[C_ROLL].set(roll)
        .at[C_PITCH].set(pitch_wire)
        .at[C_YAW].set(yawrate)
        .at[C_THRUST].set(thrust.astype(c.dtype))
        .at[C_T].set(t)
        .at[C_HAS].set(1.0)
    )  # fmt: skip
    return jnp.where(ok, new, c)


def command_kernel(c, t, v, opt):
    """The commander's command at ``t`` into the shared state ``v``; returns ``(c, v)``.

    The watchdog: no setpoint yet (inactive), a recent one (active), one older than the
    stabilise timeout (levelled: angles and rate zero), older than the shutdown timeout
    (shutdown: everything zero and the thrust locked until a zero thrust arrives).
    """
    has = c[C_HAS] != 0.0
    age = t - c[C_T]
    shut = has & (age > opt[OPT_SHUT_S])
    run = has & jnp.logical_not(shut)
    level = age > opt[OPT_STAB_S]
    wd = jnp.where(has, jnp.where(shut, 3.0, jnp.where(level, 2.0, 1.0)), 0.0)
    thrust = c[C_THRUST]
    thrust = jnp.where(
        (c[C_LOCK] != 0.0) | (thrust < 1000.0),
        0.0,
        jnp.where(thrust > 60000.0, 60000.0, thrust),
    )
    roll = jnp.where(run, jnp.where(level, 0.0, c[C_ROLL]), 0.0)
    pitch = jnp.where(run, jnp.where(level, 0.0, c[C_PITCH]), 0.0)
    yaw = jnp.where(run, -jnp.where(level, 0.0, c[C_YAW]), 0.0)
    thrust = jnp.where(run, thrust, 0.0)
    c = c.at[C_WD].set(wd).at[C_LOCK].set(jnp.where(shut, 1.0, c[C_LOCK]))
    v = v.at[V_CMD].set(roll).at[V_CMD + 1].set(pitch).at[V_CMD + 2].set(yaw)
    return c, v.at[V_THRUST].set(thrust)


def clearance_kernel(p, plane_n, plane_p, box_lo, box_hi):
    """The distance from ``p`` to the nearest plane or box (signed for planes; inf: none)."""
    p = p[:3]
    best = jnp.inf
    if plane_n.shape[0] > 0:
        terms = jnp.asarray(plane_n) * (p - jnp.asarray(plane_p))
        s = ((0.0 + terms[:, 0]) + terms[:, 1]) + terms[:, 2]
        best = jnp.min(s, initial=jnp.inf)
    if box_lo.shape[0] > 0:
        g = jnp.maximum(jnp.maximum(jnp.asarray(box_lo) - p, p - jnp.asarray(box_hi)), 0.0)
        g2 = g * g
        s = ((0.0 + g2[:, 0]) + g2[:, 1]) + g2[:, 2]
        d = jnp.sqrt(jnp.min(s, initial=jnp.inf))
        best = jnp.where(d < best, d, best)
    return best


def gate_kernel(h, dflags, t, p, speed, opt, iopt, planes, boxes):
    """The contact gate at ``t``: its contact bit in ``dflags``; returns ``(h, dflags)``.

    Contacts go off while nothing is within reach for longer than an airframe tick (checked
    again within 0.1 s), and on again as soon as something is.
    """
    free = clearance_kernel(p, planes[0], planes[1], boxes[0], boxes[1])
    free = free - opt[OPT_GATE_RADIUS] - opt[OPT_GATE_MARGIN]
    horizon = free / (speed + opt[OPT_GATE_SPEED]) - opt[OPT_AERO_DT]
    bit = int(iopt[I_CONTACT_BIT])
    off = h[H_GATE_OFF]
    far = horizon > 0.0
    was_on, was_off = off == 0.0, off != 0.0
    flags = jnp.where(
        far,
        jnp.where(was_on, dflags | bit, dflags),
        jnp.where(was_off, dflags & ~bit, dflags),
    )
    new_off = jnp.where(far, jnp.where(was_on, 1.0, off), jnp.where(was_off, 0.0, off))
    recheck = jnp.where(far, t + jnp.where(0.1 < horizon, 0.1, horizon), t)
    run = (opt[OPT_GATE_ON] != 0.0) & jnp.logical_not(t < h[H_GATE_T])
    h = h.at[H_GATE_OFF].set(jnp.where(run, new_off, off))
    h = h.at[H_GATE_T].set(jnp.where(run, recheck, h[H_GATE_T]))
    return h, jnp.where(run, flags, dflags)


def aero_kernel(
    t, v, h, bat, qpos, qvel, act, ctrl, xmat, xfrc, ncon, dist, dflags, opt, iopt, tables,
    planes, boxes,
):  # fmt: skip
    """The airframe's 100 Hz tick for one vehicle; returns ``(v, h, bat, xfrc, dflags)``.

    ``v`` gets the thrust ratio, the ground-effect thrust scale and the battery voltage; ``h``
    the gate's state and the largest contact speed; ``bat`` the battery; ``xfrc`` (the force
    body's six entries) the drag and the disturbance; ``dflags`` (an integer) the contact bit.
    ``dist`` is the disturbance after its step (wind x y z, torque x y z); ``xmat`` the force
    body's rotation, one substep behind, as ``mj_step`` leaves it; ``ncon`` the contact count.
    """
    has_act = int(iopt[I_HAS_ACT]) != 0
    src = act if has_act else ctrl
    k0 = int(iopt[I_ACT0]) if has_act else int(iopt[I_CTRL0])
    rt = src[k0 : k0 + 4]
    v = v.at[V_RATIO].set((((rt[0] + rt[1]) + rt[2]) + rt[3]) / (h[H_MASS] * GRAVITY_M_S2))
    vx, vy, vz = qvel[0], qvel[1], qvel[2]
    xfrc = _drag(v, xmat, vx - dist[0], vy - dist[1], vz - dist[2], dist, xfrc, opt)
    z = qpos[2] - opt[OPT_ROTOR_DZ]
    v = v.at[V_SCALE].set(h[H_SCALE] * ground_effect_kernel(z, opt))
    bat, vbat = battery_kernel(bat, rt, opt[OPT_AERO_DT], opt, tables[0], tables[1])
    v = v.at[V_VBAT].set(vbat)
    speed = jnp.sqrt(vx * vx + vy * vy + vz * vz)
    h, dflags = gate_kernel(h, dflags, t, qpos, speed, opt, iopt, planes, boxes)
    fastest = (ncon > 0) & (speed > h[H_MAXCS]) & (t > 0.5)
    h = h.at[H_MAXCS].set(jnp.where(fastest, speed, h[H_MAXCS]))
    return v, h, bat, xfrc, dflags


def _drag(v, R, rx, ry, rz, dist, xfrc, opt):
    """Rotor and airframe drag plus the disturbance torque; returns ``xfrc`` (six entries).

    ``(rx, ry, rz)`` is the air-relative velocity in the world frame, ``R`` the body rotation
    (row major): the rotor drag acts in the body frame, scaled by the spinning rotors' speed.
    """
    bx = R[0] * rx + R[3] * ry + R[6] * rz
    by = R[1] * rx + R[4] * ry + R[7] * rz
    bz = R[2] * rx + R[5] * ry + R[8] * rz
    omega_sum = 0.0
    for i in range(4):
        p = jnp.trunc(v[V_PWM + i])
        spin = omega_sum + (opt[OPT_OMEGA_PWM] * p + opt[OPT_OMEGA_OFF])
        omega_sum = jnp.where(p > 0.0, spin, omega_sum)
    on = opt[OPT_DRAG_ON] != 0.0
    fx = jnp.where(on, -opt[OPT_DRAG_XY] * omega_sum * bx, 0.0)
    fy = jnp.where(on, -opt[OPT_DRAG_XY] * omega_sum * by, 0.0)
    fz = jnp.where(on, -opt[OPT_DRAG_Z] * omega_sum * bz, 0.0)
    hh = opt[OPT_ARM]
    tx = dist[3] - hh * fy
    ty = dist[4] + hh * fx
    tz = dist[5]
    c = opt[OPT_BODY_C]
    out = (
        R[0] * fx + R[1] * fy + R[2] * fz - c * rx,
        R[3] * fx + R[4] * fy + R[5] * fz - c * ry,
        R[6] * fx + R[7] * fy + R[8] * fz - c * rz,
        R[0] * tx + R[1] * ty + R[2] * tz,
        R[3] * tx + R[4] * ty + R[5] * tz,
        R[6] * tx + R[7] * ty + R[8] * tz,
    )
    return jnp.stack([jnp.asarray(x, dtype=xfrc.dtype) for x in out])
