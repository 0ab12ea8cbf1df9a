"""The three action levels of the envs and how an action maps onto the vehicle's inputs.

- ``setpoint``: (roll, pitch, yaw rate, thrust) in [-1, 1], scaled by :class:`ActionLimits` and
  sent as a cflib ``send_setpoint`` over the simulated radio: latency, the commander's thrust
  floor and cap, the watchdog and the firmware's attitude and rate PIDs all apply.
- ``rates``: (roll rate, pitch rate, yaw rate, thrust). The same radio and commander carry the
  packet, but the vehicle's ``rates`` command mode bypasses the attitude loop: the packet's
  three angle fields are read as body rates and written straight into the rate PID's desired
  values (``roll_rate_desired``, ``pitch_rate_desired``, ``yaw_rate_desired``), as the
  firmware's per-axis rate mode does. The rate PID, the mixer and the battery compensation
  still run.
- ``motors``: four PWMs, held by the vehicle's ``motors`` command mode
  (:meth:`~nanoflie.sim.crazyflie.SimCrazyflie.hold_motors`) and applied at the next rate-loop
  tick; no radio, no commander, no PIDs (a policy running on board).

Each level selects the vehicle's command mode (:data:`COMMAND_MODE`); the env never swaps the
vehicle's controller or commander.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from nanoflie.core.messages import Setpoint
from nanoflie.envs.options import ActionLimits

#: Names of the action components per level, in order.
ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "setpoint": ("roll", "pitch", "yawrate", "thrust"),
    "rates": ("roll_rate", "pitch_rate", "yaw_rate", "thrust"),
    "motors": ("m1", "m2", "m3", "m4"),
}

#: The vehicle's command mode per level (``SimCrazyflie.set_command_mode``).
COMMAND_MODE: dict[str, str] = {"setpoint": "attitude", "rates": "rates", "motors": "motors"}


def action_space() -> spaces.Box:
    """Every level: four components normalised to [-1, 1]."""
    return spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)


def clip_action(action) -> list[float]:
    """The action as floats clipped to [-1, 1]; NaN reads as -1 (the lowest command)."""
    if type(action) is np.ndarray and action.ndim == 1 and action.dtype.kind == "f":
        vals = action.tolist()
    else:
        vals = [float(x) for x in action]
    return [1.0 if x > 1.0 else (x if x >= -1.0 else -1.0) for x in vals]


def thrust_from_unit(a: float, lim: ActionLimits) -> int:
    """[-1, 1] to the commander's uint16 thrust, linear between the two limits."""
    return int(lim.thrust_min_pwm + 0.5 * (a + 1.0) * (lim.thrust_max_pwm - lim.thrust_min_pwm))


def unit_from_thrust(thrust_pwm: float, lim: ActionLimits) -> float:
    """Inverse of :func:`thrust_from_unit` (for priming and for controllers in the loop)."""
    span = lim.thrust_max_pwm - lim.thrust_min_pwm
    return 2.0 * (thrust_pwm - lim.thrust_min_pwm) / span - 1.0 if span > 0 else 0.0


def setpoint_from_action(t: float, a: list[float], lim: ActionLimits) -> Setpoint:
    """cflib convention: +roll right side down, +pitch nose down, +yawrate clockwise."""
    return Setpoint(
        t,
        a[0] * lim.max_roll_deg,
        a[1] * lim.max_pitch_deg,
        a[2] * lim.max_yawrate_deg_s,
        thrust_from_unit(a[3], lim),
    )


def rate_packet_from_action(t: float, a: list[float], lim: ActionLimits) -> Setpoint:
    """Body rates omega_B (x fwd, y left, z up; deg/s) packed into a setpoint's angle fields.

    The commander negates pitch (cflib's wire) and yaw rate (the firmware's CW convention);
    the packet is packed so that the rate PID gets roll rate = omega_x, pitch rate (firmware
    +nose up) = -omega_y and yaw rate (+CCW) = omega_z.
    """
    wx = a[0] * lim.max_rate_deg_s
    wy = a[1] * lim.max_rate_deg_s
    wz = a[2] * lim.max_yawrate_deg_s
    return Setpoint(t, wx, wy, -wz, thrust_from_unit(a[3], lim))


def pwm_from_action(a: list[float], lim: ActionLimits) -> tuple[int, int, int, int]:
    """The motors level: [-1, 1] to PWM 0 .. ``motor_pwm_max`` per motor (M1..M4)."""
    half = 0.5 * lim.motor_pwm_max
    return (
        int(half * (a[0] + 1.0)),
        int(half * (a[1] + 1.0)),
        int(half * (a[2] + 1.0)),
        int(half * (a[3] + 1.0)),
    )


def unit_from_pwm(pwm: float, lim: ActionLimits) -> float:
    """Inverse of the motors mapping: PWM 0 .. motor_pwm_max to [-1, 1]."""
    return 2.0 * pwm / lim.motor_pwm_max - 1.0 if lim.motor_pwm_max > 0 else -1.0
