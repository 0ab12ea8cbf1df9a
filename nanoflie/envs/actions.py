"""The three action levels of the envs and the adapters that feed them into the vehicle.

- ``setpoint``: (roll, pitch, yaw rate, thrust) in [-1, 1], scaled by :class:`ActionLimits` and
  sent as a cflib ``send_setpoint`` over the simulated radio: latency, the commander's thrust
  floor and cap, the watchdog and the firmware's attitude and rate PIDs all apply.
- ``rates``: (roll rate, pitch rate, yaw rate, thrust). The same radio and commander carry the
  packet, but :class:`RateCommandAdapter` replaces the attitude loop: the packet's three angle
  fields are read as body rates and written straight into the rate PID's desired values
  (``roll_rate_desired``, ``pitch_rate_desired``, ``yaw_rate_desired``), as the firmware's
  per-axis rate mode does. The rate PID, the mixer and the battery compensation still run.
- ``motors``: four PWMs, written by :class:`MotorCommandAdapter` into the mixer's output at the
  next rate-loop tick; no radio, no commander, no PIDs (a policy running on board).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from nanoflie.envs.options import ActionLimits
from nanoflie.messages import Setpoint
from nanoflie.sim.firmware.stabilizer import AttitudeCommand, AttitudeRateController

#: Names of the action components per level, in order.
ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "setpoint": ("roll", "pitch", "yawrate", "thrust"),
    "rates": ("roll_rate", "pitch_rate", "yaw_rate", "thrust"),
    "motors": ("m1", "m2", "m3", "m4"),
}


def action_space() -> spaces.Box:
    """Every level: four components normalised to [-1, 1]."""
    return spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)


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


class RateCommandAdapter:
    """Stands in for ``vehicle.controller``: bypasses the attitude PID (rates action level).

    ``attitude_update`` copies the commander's (rate-packed) angles into the wrapped
    controller's desired rates; ``rate_update``, ``mix`` and ``reset`` are the firmware's own.
    """

    def __init__(self, inner: AttitudeRateController):
        self.inner = inner

    @property
    def profile(self):
        return self.inner.profile

    def set_gains(self, **changes) -> None:
        self.inner.set_gains(**changes)

    def reset(self, yaw_actual_deg: float) -> None:
        self.inner.reset(yaw_actual_deg)

    def attitude_update(self, cmd: AttitudeCommand, roll: float, pitch: float, yaw: float) -> None:
        c = self.inner
        c.roll_rate_desired = cmd.roll_deg
        c.pitch_rate_desired = cmd.pitch_deg
        c.yaw_rate_desired = cmd.yawrate_deg_s

    def rate_update(self, gyro_x: float, gyro_y: float, gyro_z: float) -> None:
        self.inner.rate_update(gyro_x, gyro_y, gyro_z)

    def mix(self, thrust: float) -> tuple[int, int, int, int]:
        return self.inner.mix(thrust)


@dataclass
class ArmedCommander:
    """Stands in for ``vehicle.commander`` at the motors level: always armed, no watchdog.

    The firmware tick only reaches the mixer while the commander's thrust is positive; this
    keeps it so, and :class:`MotorCommandAdapter` ignores the thrust it is handed.
    """

    armed: bool = True
    watchdog_state: str = "bypassed"
    thrust_locked: bool = False

    def receive(self, sp: Setpoint, t: float | None = None) -> None:
        """Setpoints are ignored at the motors level."""

    def command(self, t: float) -> AttitudeCommand:
        return AttitudeCommand(0.0, 0.0, 0.0, 1.0 if self.armed else 0.0)


class MotorCommandAdapter:
    """Stands in for ``vehicle.controller``: the mixer returns the policy's PWMs (motors level)."""

    def __init__(self, inner: AttitudeRateController):
        self.inner = inner
        self.pwm: tuple[int, int, int, int] = (0, 0, 0, 0)

    @property
    def profile(self):
        return self.inner.profile

    def set_gains(self, **changes) -> None:
        self.inner.set_gains(**changes)

    def reset(self, yaw_actual_deg: float) -> None:
        self.inner.reset(yaw_actual_deg)

    def attitude_update(self, cmd: AttitudeCommand, roll: float, pitch: float, yaw: float) -> None:
        """No attitude loop."""

    def rate_update(self, gyro_x: float, gyro_y: float, gyro_z: float) -> None:
        """No rate loop."""

    def mix(self, thrust: float) -> tuple[int, int, int, int]:
        return self.pwm

    def set_from_action(self, a: list[float], lim: ActionLimits) -> None:
        half = 0.5 * lim.motor_pwm_max
        self.pwm = tuple(int(half * (x + 1.0)) for x in a)  # type: ignore[assignment]


def unit_from_pwm(pwm: float, lim: ActionLimits) -> float:
    """Inverse of the motors mapping: PWM 0 .. motor_pwm_max to [-1, 1]."""
    return 2.0 * pwm / lim.motor_pwm_max - 1.0 if lim.motor_pwm_max > 0 else -1.0
