"""JAX twin of the free-flight rigid-body step (:func:`nanoflie.sim.freeflight.freeflight_step`).

One ``mj_step`` of a free vehicle without contacts, semi-implicit Euler: the rotation from the
normalised quaternion, the four rotors' lagged thrusts along their gears at their sites, the
external wrench, gravity, the gyro and accelerometer at the state before the step, then the
rotor lag, the velocities, the position and the quaternion. The operations are those of the
numba step, in its order; XLA's ``exp``, ``sin`` and ``cos`` are not libm's, so the results
agree with it to rounding. The parameter row ``p`` has the layout ``P_*`` of that module.
"""

from __future__ import annotations

import jax.numpy as jnp

from nanoflie.sim.freeflight import P_CHI, P_CLO, P_DT, P_G, P_GEAR, P_I, P_MASS, P_SITE, P_TAU


def freeflight_step(qpos, qvel, act, a0, ctrl, c0, xfrc, p, sens, gyro, acc, xmat):
    """One step of the free vehicle; returns ``(qpos, qvel, act, sens, xmat)``.

    ``act[a0 + j]`` and ``ctrl[c0 + j]`` are rotor j's (``a0``, ``c0``, and the sensor
    addresses ``gyro`` and ``acc``, are Python ints); ``xfrc`` the body's applied wrench
    (force, torque; world frame); ``sens`` and ``xmat`` get the sensors and the rotation at the
    state before the step, as ``mj_step`` leaves them.
    """
    R = _rotation(qpos)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    xmat = jnp.stack(R).astype(xmat.dtype)
    fx = fy = fz = tx = ty = tz = 0.0
    for j in range(4):
        f = act[a0 + j]
        g = P_GEAR + 6 * j
        s = P_SITE + 3 * j
        gx, gy, gz = f * p[g], f * p[g + 1], f * p[g + 2]
        fx = fx + gx
        fy = fy + gy
        fz = fz + gz
        tx = tx + (f * p[g + 3] + p[s + 1] * gz - p[s + 2] * gy)
        ty = ty + (f * p[g + 4] + p[s + 2] * gx - p[s] * gz)
        tz = tz + (f * p[g + 5] + p[s] * gy - p[s + 1] * gx)
    ex, ey, ez = xfrc[3], xfrc[4], xfrc[5]  # the external torque into the body frame
    tx = tx + (r00 * ex + r10 * ey + r20 * ez)
    ty = ty + (r01 * ex + r11 * ey + r21 * ez)
    tz = tz + (r02 * ex + r12 * ey + r22 * ez)
    m = p[P_MASS]
    ax = (r00 * fx + r01 * fy + r02 * fz + xfrc[0]) / m + p[P_G]
    ay = (r10 * fx + r11 * fy + r12 * fz + xfrc[1]) / m + p[P_G + 1]
    az = (r20 * fx + r21 * fy + r22 * fz + xfrc[2]) / m + p[P_G + 2]
    wx, wy, wz = qvel[3], qvel[4], qvel[5]
    ix, iy, iz = p[P_I], p[P_I + 1], p[P_I + 2]
    hx, hy, hz = ix * wx, iy * wy, iz * wz
    dwx = (tx - (wy * hz - wz * hy)) / ix
    dwy = (ty - (wz * hx - wx * hz)) / iy
    dwz = (tz - (wx * hy - wy * hx)) / iz
    bx, by, bz = ax - p[P_G], ay - p[P_G + 1], az - p[P_G + 2]
    sens = sens.at[gyro : gyro + 3].set(jnp.stack([wx, wy, wz]))
    sens = sens.at[acc].set(r00 * bx + r10 * by + r20 * bz)
    sens = sens.at[acc + 1].set(r01 * bx + r11 * by + r21 * bz)
    sens = sens.at[acc + 2].set(r02 * bx + r12 * by + r22 * bz)
    dt = p[P_DT]
    act = _rotor_lag(act, a0, ctrl, c0, p, dt)
    vx, vy, vz = qvel[0] + dt * ax, qvel[1] + dt * ay, qvel[2] + dt * az
    wx, wy, wz = wx + dt * dwx, wy + dt * dwy, wz + dt * dwz
    qvel = jnp.stack([vx, vy, vz, wx, wy, wz]).astype(qvel.dtype)
    pos = jnp.stack([qpos[0] + dt * vx, qpos[1] + dt * vy, qpos[2] + dt * vz])
    quat = _integrate_quat(qpos, wx, wy, wz, dt)
    qpos = qpos.at[0:3].set(pos).at[3:7].set(quat)
    return qpos, qvel, act, sens, xmat


def _rotation(qpos):
    """The rotation matrix (row major, nine entries) of the normalised quaternion in qpos."""
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    nq = jnp.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    r01, r10 = 2 * (qx * qy - qw * qz), 2 * (qx * qy + qw * qz)
    r02, r20 = 2 * (qx * qz + qw * qy), 2 * (qx * qz - qw * qy)
    r12, r21 = 2 * (qy * qz - qw * qx), 2 * (qy * qz + qw * qx)
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22)


def _rotor_lag(act, a0, ctrl, c0, p, dt):
    """Each rotor's first-order lag toward its clamped control (``dyntype`` filterexact)."""
    for j in range(4):
        c = jnp.minimum(jnp.maximum(ctrl[c0 + j], p[P_CLO + j]), p[P_CHI + j])
        tau = p[P_TAU + j]
        a = act[a0 + j]
        act = act.at[a0 + j].set(a + (c - a) / tau * tau * (1.0 - jnp.exp(-dt / tau)))
    return act


def _integrate_quat(qpos, wx, wy, wz, dt):
    """``mju_quatIntegrate``: the quaternion rotated by ``w dt`` in the body frame."""
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    nq = jnp.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    wn = jnp.sqrt(wx * wx + wy * wy + wz * wz)
    still = wn < 1e-15
    wn_safe = jnp.where(still, 1.0, wn)
    half = 0.5 * wn_safe * dt
    sn = jnp.sin(half) / wn_safe
    cw = jnp.where(still, 1.0, jnp.cos(half))
    sx = jnp.where(still, 0.0, wx * sn)
    sy = jnp.where(still, 0.0, wy * sn)
    sz = jnp.where(still, 0.0, wz * sn)
    nw = qw * cw - qx * sx - qy * sy - qz * sz
    nx = qw * sx + qx * cw + qy * sz - qz * sy
    ny = qw * sy - qx * sz + qy * cw + qz * sx
    nz = qw * sz + qx * sy - qy * sx + qz * cw
    nn = jnp.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return jnp.stack([nw / nn, nx / nn, ny / nn, nz / nn])
