"""The state the airframe and the onboard firmware share, and the compiled 500 Hz tick.

One float64 array (:func:`new_shared_state`, layout ``V_*``) joins the two halves of the
vehicle: the firmware writes the IMU sample, the fusion's Euler angles, the commander's
command and the motor PWMs; the airframe writes the battery voltage, the ground-effect thrust
scale and the thrust ratio the IMU vibration follows, and reads the PWMs back for the rotor
drag. :func:`onboard_tick` runs a whole calibrated rate-loop tick (IMU, fusion, attitude and
rate PIDs or their bypasses, mixer, thrust curve) compiled, from the same kernels the Python
objects call (:meth:`~nanoflie.sim.onboard.OnboardFirmware.tick_python`).
"""

from __future__ import annotations

import numpy as np

from nanoflie.core.constants import DEG_PER_RAD, GRAVITY_M_S2
from nanoflie.core.jit import njit
from nanoflie.firmware.mahony import mahony_euler, mahony_kernel
from nanoflie.firmware.mixer import mix_kernel
from nanoflie.firmware.stabilizer import (
    MODE_ON_ERROR,
    MODE_SHIFT,
    MODE_VBAT_COMP,
    MODE_YAW_RATE,
    attitude_kernel,
    rate_kernel,
)
from nanoflie.sim.sensors.imu import imu_kernel

INV_G = 1.0 / GRAVITY_M_S2

# Layout of the shared state.
V_BIAS = 0  # gyro bias from the start-up calibration, deg/s (3)
V_GYRO = 3  # last gyro sample, deg/s (3)
V_ACC = 6  # last accelerometer sample, g (3)
V_EULER = 9  # fusion roll, pitch, yaw, deg (3)
V_CMD = 12  # commander roll, pitch, yaw rate at the last attitude update (3)
V_THRUST = 15  # commander thrust at the last attitude update
V_VBAT = 16  # battery voltage
V_SCALE = 17  # thrust_scale times the ground-effect gain
V_RATIO = 18  # total rotor thrust over hover thrust (IMU vibration)
V_MGAIN = 19  # per-motor imbalance (4)
V_POLY = 23  # thrust curve coefficients (4)
V_PWM = 27  # motor PWMs (4)
V_MOTOR_CMD = 31  # the PWMs the "motors" command mode holds (4)
V_SIZE = 35

# onboard_tick flags: these, and the controller's mode_flags (MODE_*, bits 4 to 32).
TICK_FUSION = 1  # the fusion updates on this tick
TICK_ATTITUDE = 2  # the attitude loop runs on this tick
TICK_RATES = 64  # "rates" mode: the commander's angles are the desired body rates
TICK_MOTORS = 128  # "motors" mode: the held PWMs go to the motors, no PIDs


def new_shared_state(
    thrust_poly: tuple[float, ...], motor_gain: list[float], thrust_scale: float, vbat: float
) -> np.ndarray:
    """The shared state at power-on: level accelerometer, motors off."""
    v = np.zeros(V_SIZE)
    v[V_ACC + 2] = 1.0
    v[V_POLY : V_POLY + 4] = thrust_poly
    v[V_MGAIN : V_MGAIN + 4] = motor_gain
    v[V_SCALE] = thrust_scale
    v[V_VBAT] = vbat
    return v


@njit
def compensate(thrust: float, vbat: float) -> float:
    """Current firmware's battery compensation: scale PWM so thrust is voltage-independent."""
    if vbat <= 2.0:
        return thrust
    return min(65535.0, thrust * 4.2 / vbat)


@njit
def _rotor_thrust(v: np.ndarray, i: int, pwm: int) -> float:
    if pwm <= 0:
        return 0.0
    x = v[V_VBAT] * (1.0 / 65535.0) * pwm
    f = (
        (v[V_POLY] + x * (v[V_POLY + 1] + x * (v[V_POLY + 2] + x * v[V_POLY + 3])))
        * v[V_SCALE]
        * v[V_MGAIN + i]
    )
    return f if f > 0.0 else 0.0


@njit
def motors_kernel(
    v: np.ndarray, ctrl: np.ndarray, c: int, p0: int, p1: int, p2: int, p3: int
) -> None:
    """PWM to commanded rotor thrust (the thrust curve at the battery voltage) into ``ctrl``."""
    v[V_PWM] = p0
    v[V_PWM + 1] = p1
    v[V_PWM + 2] = p2
    v[V_PWM + 3] = p3
    ctrl[c] = _rotor_thrust(v, 0, p0)
    ctrl[c + 1] = _rotor_thrust(v, 1, p1)
    ctrl[c + 2] = _rotor_thrust(v, 2, p2)
    ctrl[c + 3] = _rotor_thrust(v, 3, p3)


@njit
def held_motors_kernel(v: np.ndarray, ctrl: np.ndarray, c: int) -> None:
    """The "motors" command mode: the held PWMs to the motors."""
    m = V_MOTOR_CMD
    motors_kernel(v, ctrl, c, int(v[m]), int(v[m + 1]), int(v[m + 2]), int(v[m + 3]))


@njit
def _attitude_step(
    v: np.ndarray,
    pid: np.ndarray,
    gains: np.ndarray,
    out: np.ndarray,
    att_dt: float,
    flags: int,
) -> None:
    """The attitude loop (or its "rates" bypass) on the command in ``v``."""
    if v[V_THRUST] <= 0.0:
        pid[:] = 0.0
        out[:] = 0.0
        out[3] = v[V_EULER + 2]
    elif flags & TICK_RATES:
        out[0] = v[V_CMD]
        out[1] = v[V_CMD + 1]
        out[2] = v[V_CMD + 2]
    else:
        attitude_kernel(
            pid,
            gains,
            out,
            v[V_CMD],
            v[V_CMD + 1],
            v[V_CMD + 2],
            v[V_EULER],
            v[V_EULER + 1],
            v[V_EULER + 2],
            att_dt,
            (flags & MODE_ON_ERROR) != 0,
            (flags & MODE_YAW_RATE) != 0,
        )


@njit
def onboard_tick(
    sd: np.ndarray,
    ga: int,
    aa: int,
    noise: np.ndarray,
    imu: np.ndarray,
    v: np.ndarray,
    fusion: np.ndarray,
    two_kp: float,
    two_ki: float,
    fusion_dt: float,
    pid: np.ndarray,
    gains: np.ndarray,
    out: np.ndarray,
    att_dt: float,
    rate_dt: float,
    ctrl: np.ndarray,
    c: int,
    flags: int,
) -> None:
    """One calibrated rate-loop tick: :meth:`OnboardFirmware.tick_python`, compiled."""
    gx, gy, gz, ax, ay, az = imu_kernel(
        noise, imu, sd[ga], sd[ga + 1], sd[ga + 2], sd[aa], sd[aa + 1], sd[aa + 2], v[V_RATIO]
    )
    gx = gx * DEG_PER_RAD - v[V_BIAS]
    gy = gy * DEG_PER_RAD - v[V_BIAS + 1]
    gz = gz * DEG_PER_RAD - v[V_BIAS + 2]
    ax, ay, az = ax * INV_G, ay * INV_G, az * INV_G
    v[V_GYRO] = gx
    v[V_GYRO + 1] = gy
    v[V_GYRO + 2] = gz
    v[V_ACC] = ax
    v[V_ACC + 1] = ay
    v[V_ACC + 2] = az
    if flags & TICK_FUSION:
        mahony_kernel(fusion, gx, gy, gz, ax, ay, az, fusion_dt, two_kp, two_ki)
        roll, pitch, yaw = mahony_euler(fusion)
        v[V_EULER] = roll
        v[V_EULER + 1] = pitch
        v[V_EULER + 2] = yaw
    if flags & TICK_MOTORS:
        held_motors_kernel(v, ctrl, c)
        return
    if flags & TICK_ATTITUDE:
        _attitude_step(v, pid, gains, out, att_dt, flags)
    thrust = v[V_THRUST]
    if thrust <= 0.0:
        motors_kernel(v, ctrl, c, 0, 0, 0, 0)
        return
    if flags & MODE_VBAT_COMP:
        thrust = compensate(thrust, v[V_VBAT])
    rate_kernel(pid, gains, out, gx, gy, gz, rate_dt, (flags & MODE_ON_ERROR) != 0)
    p0, p1, p2, p3 = mix_kernel(thrust, out[4], out[5], -out[6], (flags & MODE_SHIFT) != 0)
    motors_kernel(v, ctrl, c, p0, p1, p2, p3)
