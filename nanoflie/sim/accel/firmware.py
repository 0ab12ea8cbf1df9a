"""The 500 Hz firmware tick in JAX: the twin of :func:`nanoflie.sim.onboard_tick.onboard_tick`.

Each function here is a pure single-row twin of a numba kernel: the same positional arguments
(each array one row, as a jax array), and instead of writing into its arrays it returns new
ones, in the order its docstring gives, followed by any scalar the numba kernel returns. The
branches of the numba code become selects, so the functions work under ``jax.vmap`` and in
``jax.lax.scan``; flags are traced integers tested with ``&``. Python's ``int(x)`` on a float
is ``jnp.trunc`` and its float ``%`` is ``jnp.mod``. PWMs stay float64 holding whole numbers.

Call and trace everything inside :func:`nanoflie.sim.accel.x64`.
"""

from __future__ import annotations

import jax.numpy as jnp

from nanoflie.core.constants import DEG_PER_RAD, RAD_PER_DEG
from nanoflie.firmware.mixer import PWM_MAX
from nanoflie.firmware.pid import INT16_MAX
from nanoflie.firmware.stabilizer import (
    MODE_ON_ERROR,
    MODE_SHIFT,
    MODE_VBAT_COMP,
    MODE_YAW_RATE,
)
from nanoflie.sim.onboard_tick import (
    INV_G,
    TICK_ATTITUDE,
    TICK_FUSION,
    TICK_MOTORS,
    TICK_RATES,
    V_ACC,
    V_BIAS,
    V_CMD,
    V_EULER,
    V_GYRO,
    V_MGAIN,
    V_MOTOR_CMD,
    V_POLY,
    V_PWM,
    V_RATIO,
    V_SCALE,
    V_THRUST,
    V_VBAT,
)

_PWM_MAX = float(PWM_MAX)


def _clamp(x, lo, hi):
    """``hi if x > hi else (lo if x < lo else x)``, the order the numba code tests in."""
    return jnp.where(x > hi, hi, jnp.where(x < lo, lo, x))


# -- the IMU and the fusion ------------------------------------------------------------------
def imu_kernel(n, p, gx, gy, gz, ax, ay, az, thrust_ratio):
    """:func:`~nanoflie.sim.sensors.imu.imu_kernel`: returns ``p`` and the six noisy readings."""
    w = p[6]
    p = p.at[0:3].set(p[0:3] + w * n[6:9])
    vr = jnp.where(thrust_ratio > 0.0, thrust_ratio, 0.0)
    sg = jnp.hypot(p[7], p[8] * vr)
    sa = jnp.hypot(p[9], p[10] * vr)
    return (
        p,
        gx + p[0] + sg * n[0],
        gy + p[1] + sg * n[1],
        gz + p[2] + sg * n[2],
        ax + p[3] + sa * n[3],
        ay + p[4] + sa * n[4],
        az + p[5] + sa * n[5],
    )


def mahony_kernel(s, gx, gy, gz, ax, ay, az, dt, two_kp, two_ki):
    """:func:`~nanoflie.firmware.mahony.mahony_kernel`: returns the new state ``s``."""
    g = jnp.stack([gx, gy, gz]) * RAD_PER_DEG
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    n2 = ax * ax + ay * ay + az * az
    have_acc = n2 > 0.0
    inv = 1.0 / jnp.sqrt(jnp.where(have_acc, n2, 1.0))
    ax, ay, az = ax * inv, ay * inv, az * inv
    # Half the predicted gravity direction in the body frame.
    vx = q1 * q3 - q0 * q2
    vy = q0 * q1 + q2 * q3
    vz = q0 * q0 - 0.5 + q3 * q3
    e = jnp.stack([ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx])
    use_ki = two_ki > 0.0
    ifb = jnp.where(use_ki, s[4:7] + two_ki * e * dt, 0.0)
    g_acc = jnp.where(use_ki, g + ifb, g) + two_kp * e
    g = jnp.where(have_acc, g_acc, g)
    ifb = jnp.where(have_acc, ifb, s[4:7])
    gx, gy, gz = g * (0.5 * dt)
    n0 = q0 + (-q1 * gx - q2 * gy - q3 * gz)
    n1 = q1 + (q0 * gx + q2 * gz - q3 * gy)
    n2q = q2 + (q0 * gy - q1 * gz + q3 * gx)
    n3 = q3 + (q0 * gz + q1 * gy - q2 * gx)
    inv = 1.0 / jnp.sqrt(n0 * n0 + n1 * n1 + n2q * n2q + n3 * n3)
    q = jnp.stack([n0 * inv, n1 * inv, n2q * inv, n3 * inv])
    return jnp.concatenate([q, ifb])


def mahony_euler(s):
    """:func:`~nanoflie.firmware.mahony.mahony_euler`: roll, pitch and yaw in degrees."""
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    gx = 2.0 * (q1 * q3 - q0 * q2)
    gy = 2.0 * (q0 * q1 + q2 * q3)
    gz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    gx = jnp.maximum(-1.0, jnp.minimum(1.0, gx))
    yaw = jnp.arctan2(2.0 * (q0 * q3 + q1 * q2), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    return (
        jnp.arctan2(gy, gz) * DEG_PER_RAD,
        jnp.arcsin(gx) * DEG_PER_RAD,
        yaw * DEG_PER_RAD,
    )


# -- the PIDs ---------------------------------------------------------------------------------
def wrap_deg(angle):
    """:func:`~nanoflie.firmware.pid.wrap_deg`: an angle in degrees wrapped to (-180, 180]."""
    a = jnp.mod(angle + 180.0, 360.0) - 180.0
    return jnp.where(a == -180.0, 180.0, a)


def saturate_int16(x):
    """:func:`~nanoflie.firmware.pid.saturate_int16`: clamped to +-32767, else truncated to 0."""
    return jnp.where(x > INT16_MAX, INT16_MAX, jnp.where(x < -INT16_MAX, -INT16_MAX, jnp.trunc(x)))


def pid_kernel(
    st, desired, measured, dt, kp, ki, kd, i_limit, output_limit, on_error, error_given, error
):
    """:func:`~nanoflie.firmware.pid.pid_kernel`: returns the new state ``st`` and the output."""
    e = jnp.where(error_given, error, desired - measured)
    integ = _clamp(st[0] + e * dt, -i_limit, i_limit)
    d_meas = jnp.where(st[6] != 0.0, -(measured - st[2]) / dt, 0.0)
    deriv = jnp.where(on_error, (e - st[1]) / dt, d_meas)
    op, oi, od = kp * e, ki * integ, kd * deriv
    out = op + oi + od
    out = jnp.where(output_limit > 0.0, _clamp(out, -output_limit, output_limit), out)
    return jnp.stack([integ, e, measured, op, oi, od, jnp.ones_like(integ)]), out


def _pid_row(st, g, desired, measured, dt, on_error):
    """:func:`~nanoflie.firmware.stabilizer._pid_row`: returns ``st`` and the output."""
    return pid_kernel(st, desired, measured, dt, g[0], g[1], g[2], g[3], g[4], on_error, False, 0.0)


def attitude_kernel(
    pid, gains, out, roll_cmd, pitch_cmd, yawrate_cmd, roll, pitch, yaw, dt, on_error,
    yaw_rate_mode,
):  # fmt: skip
    """:func:`~nanoflie.firmware.stabilizer.attitude_kernel`: returns ``pid``, ``out``."""
    st0, o0 = _pid_row(pid[0], gains[0], roll_cmd, roll, dt, on_error)
    st1, o1 = _pid_row(pid[1], gains[1], pitch_cmd, pitch, dt, on_error)
    yaw_sp = wrap_deg(out[3] + yawrate_cmd * dt)
    err = wrap_deg(yaw_sp - yaw)
    g = gains[2]
    st2, o2 = pid_kernel(pid[2], 0.0, yaw, dt, g[0], g[1], g[2], g[3], g[4], on_error, True, err)
    st2 = jnp.where(yaw_rate_mode, pid[2], st2)
    o2 = jnp.where(yaw_rate_mode, yawrate_cmd, o2)
    o3 = jnp.where(yaw_rate_mode, out[3], yaw_sp)
    pid = pid.at[0].set(st0).at[1].set(st1).at[2].set(st2)
    out = out.at[0].set(o0).at[1].set(o1).at[2].set(o2).at[3].set(o3)
    return pid, out


def rate_kernel(pid, gains, out, gyro_x, gyro_y, gyro_z, dt, on_error):
    """:func:`~nanoflie.firmware.stabilizer.rate_kernel`: returns ``pid``, ``out``."""
    st3, o4 = _pid_row(pid[3], gains[3], out[0], gyro_x, dt, on_error)
    st4, o5 = _pid_row(pid[4], gains[4], out[1], -gyro_y, dt, on_error)
    st5, o6 = _pid_row(pid[5], gains[5], out[2], gyro_z, dt, on_error)
    pid = pid.at[3].set(st3).at[4].set(st4).at[5].set(st5)
    out = out.at[4].set(saturate_int16(o4)).at[5].set(saturate_int16(o5))
    return pid, out.at[6].set(saturate_int16(o6))


# -- the mixer and the motors -----------------------------------------------------------------
def _limit(x):
    """:func:`~nanoflie.firmware.mixer._limit`: 0 .. 65535, truncated (as a float)."""
    return jnp.where(x <= 0.0, 0.0, jnp.where(x >= _PWM_MAX, _PWM_MAX, jnp.trunc(x)))


def mix_kernel(thrust, roll, pitch, yaw, shift):
    """:func:`~nanoflie.firmware.mixer.mix_kernel`: the four PWMs (whole-number floats)."""
    r = roll / 2.0
    p = pitch / 2.0
    m = jnp.stack([thrust - r + p + yaw, thrust - r - p - yaw,
                   thrust + r - p + yaw, thrust + r + p - yaw])  # fmt: skip
    top = jnp.max(m)
    m = jnp.where(shift & (top > _PWM_MAX), m - (top - _PWM_MAX), m)
    m = _limit(m)
    return m[0], m[1], m[2], m[3]


def compensate(thrust, vbat):
    """:func:`~nanoflie.sim.onboard_tick.compensate`: the battery compensation of the PWM."""
    return jnp.where(vbat <= 2.0, thrust, jnp.minimum(65535.0, thrust * 4.2 / vbat))


def _rotor_thrust(v, pwm):
    """:func:`~nanoflie.sim.onboard_tick._rotor_thrust` for the four motors at once."""
    x = v[V_VBAT] * (1.0 / 65535.0) * pwm
    a, b, c, d = v[V_POLY], v[V_POLY + 1], v[V_POLY + 2], v[V_POLY + 3]
    f = (a + x * (b + x * (c + x * d))) * v[V_SCALE] * v[V_MGAIN : V_MGAIN + 4]
    return jnp.where(pwm <= 0.0, 0.0, jnp.where(f > 0.0, f, 0.0))


def motors_kernel(v, ctrl, c, p0, p1, p2, p3):
    """:func:`~nanoflie.sim.onboard_tick.motors_kernel` (``c`` static): returns ``v``, ``ctrl``."""
    pwm = jnp.stack([p0, p1, p2, p3]).astype(v.dtype)
    v = v.at[V_PWM : V_PWM + 4].set(pwm)
    return v, ctrl.at[c : c + 4].set(_rotor_thrust(v, pwm))


def held_motors_kernel(v, ctrl, c):
    """:func:`~nanoflie.sim.onboard_tick.held_motors_kernel`: returns ``v``, ``ctrl``."""
    p = jnp.trunc(v[V_MOTOR_CMD : V_MOTOR_CMD + 4])
    return motors_kernel(v, ctrl, c, p[0], p[1], p[2], p[3])


# -- the tick ---------------------------------------------------------------------------------
def _attitude_step(v, pid, gains, out, att_dt, flags):
    """:func:`~nanoflie.sim.onboard_tick._attitude_step`: returns ``pid``, ``out``."""
    cmd = v[V_CMD : V_CMD + 3]
    e = v[V_EULER : V_EULER + 3]
    pid_a, out_a = attitude_kernel(
        pid, gains, out, cmd[0], cmd[1], cmd[2], e[0], e[1], e[2], att_dt,
        (flags & MODE_ON_ERROR) != 0, (flags & MODE_YAW_RATE) != 0,
    )  # fmt: skip
    rates = (flags & TICK_RATES) != 0
    pid_a = jnp.where(rates, pid, pid_a)
    out_a = jnp.where(rates, out.at[0:3].set(cmd), out_a)
    off = v[V_THRUST] <= 0.0
    pid_a = jnp.where(off, jnp.zeros_like(pid), pid_a)
    out_a = jnp.where(off, jnp.zeros_like(out).at[3].set(e[2]), out_a)
    return pid_a, out_a


def _sample(sd, ga, aa, noise, imu, v):
    """The IMU sample in deg/s (bias removed) and g: returns ``imu``, ``v`` and the six."""
    imu, gx, gy, gz, ax, ay, az = imu_kernel(
        noise, imu, sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], v[V_RATIO]
    )
    gx = gx * DEG_PER_RAD - v[V_BIAS]
    gy = gy * DEG_PER_RAD - v[V_BIAS + 1]
    gz = gz * DEG_PER_RAD - v[V_BIAS + 2]
    ax, ay, az = ax * INV_G, ay * INV_G, az * INV_G
    v = v.at[V_GYRO : V_GYRO + 3].set(jnp.stack([gx, gy, gz]))
    v = v.at[V_ACC : V_ACC + 3].set(jnp.stack([ax, ay, az]))
    return imu, v, (gx, gy, gz, ax, ay, az)


def onboard_tick(
    sd, ga, aa, noise, imu, v, fusion, two_kp, two_ki, fusion_dt, pid, gains, out, att_dt,
    rate_dt, ctrl, c, flags,
):  # fmt: skip
    """:func:`~nanoflie.sim.onboard_tick.onboard_tick` on one row (``ga``, ``aa``, ``c`` static).

    Returns ``imu``, ``v``, ``fusion``, ``pid``, ``out`` and ``ctrl``, as the numba tick leaves
    them: its early returns (the "motors" mode, zero thrust) are selects between the paths.
    """
    imu, v, (gx, gy, gz, ax, ay, az) = _sample(sd, ga, aa, noise, imu, v)
    fuse = (flags & TICK_FUSION) != 0
    fusion = jnp.where(
        fuse, mahony_kernel(fusion, gx, gy, gz, ax, ay, az, fusion_dt, two_kp, two_ki), fusion
    )
    euler = jnp.stack(mahony_euler(fusion))
    v = v.at[V_EULER : V_EULER + 3].set(jnp.where(fuse, euler, v[V_EULER : V_EULER + 3]))
    pid_a, out_a = _attitude_step(v, pid, gains, out, att_dt, flags)
    att = (flags & TICK_ATTITUDE) != 0
    pid_a = jnp.where(att, pid_a, pid)
    out_a = jnp.where(att, out_a, out)
    thrust = v[V_THRUST]
    thrust_c = jnp.where((flags & MODE_VBAT_COMP) != 0, compensate(thrust, v[V_VBAT]), thrust)
    pid_r, out_r = rate_kernel(
        pid_a, gains, out_a, gx, gy, gz, rate_dt, (flags & MODE_ON_ERROR) != 0
    )
    pwm = jnp.stack(mix_kernel(thrust_c, out_r[4], out_r[5], -out_r[6], (flags & MODE_SHIFT) != 0))
    off = thrust <= 0.0
    pid_r = jnp.where(off, pid_a, pid_r)
    out_r = jnp.where(off, out_a, out_r)
    pwm = jnp.where(off, 0.0, pwm)
    held = (flags & TICK_MOTORS) != 0
    pid_r = jnp.where(held, pid, pid_r)
    out_r = jnp.where(held, out, out_r)
    pwm = jnp.where(held, jnp.trunc(v[V_MOTOR_CMD : V_MOTOR_CMD + 4]), pwm)
    v, ctrl = motors_kernel(v, ctrl, c, pwm[0], pwm[1], pwm[2], pwm[3])
    return imu, v, fusion, pid_r, out_r, ctrl
