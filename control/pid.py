"""The Crazyflie firmware PID (``src/utils/src/pid.c``), as a small pure step function.

e = desired - measured; P = kp e; the integral accumulates e dt and is clamped to
+/- i_limit before it is multiplied by ki. The derivative is taken on the error
(2014 firmware, ``derivative="error"``) or on the negated measurement (current firmware,
``derivative="measurement"``), so setpoint steps do not kick the D term.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

DerivativeMode = Literal["error", "measurement"]


@dataclass(frozen=True, slots=True)
class PidGains:
    kp: float
    ki: float
    kd: float
    i_limit: float
    output_limit: float = 0.0  # 0 disables the output clamp


@dataclass(slots=True)
class PidState:
    """Mutable state of one PID; ``reset`` matches the firmware's ``pidReset``."""

    integ: float = 0.0
    prev_error: float = 0.0
    prev_measured: float = 0.0
    out_p: float = 0.0
    out_i: float = 0.0
    out_d: float = 0.0
    primed: bool = False

    def reset(self) -> None:
        self.integ = 0.0
        self.prev_error = 0.0
        self.prev_measured = 0.0
        self.out_p = self.out_i = self.out_d = 0.0
        self.primed = False


def pid_step(
    state: PidState,
    desired: float,
    measured: float,
    dt: float,
    gains: PidGains,
    derivative: DerivativeMode = "error",
    error: float | None = None,
) -> float:
    """One firmware PID update; mutates ``state`` and returns the output.

    ``error`` overrides ``desired - measured`` (the yaw controller passes a wrapped error).
    """
    e = desired - measured if error is None else error
    integ = state.integ + e * dt
    if integ > gains.i_limit:
        integ = gains.i_limit
    elif integ < -gains.i_limit:
        integ = -gains.i_limit
    state.integ = integ
    if derivative == "error":
        deriv = (e - state.prev_error) / dt
    else:
        deriv = -(measured - state.prev_measured) / dt if state.primed else 0.0
    state.out_p = gains.kp * e
    state.out_i = gains.ki * integ
    state.out_d = gains.kd * deriv
    out = state.out_p + state.out_i + state.out_d
    lim = gains.output_limit
    if lim > 0.0:
        if out > lim:
            out = lim
        elif out < -lim:
            out = -lim
    state.prev_error = e
    state.prev_measured = measured
    state.primed = True
    return out


def wrap_deg(angle: float) -> float:
    """Wrap an angle in degrees to (-180, 180]."""
    a = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


INT16_MAX = 32767.0


def saturate_int16(x: float) -> float:
    """The firmware's ``saturateSignedInt16`` on a float output (kept as float)."""
    if x > INT16_MAX:
        return INT16_MAX
    if x < -INT16_MAX:
        return -INT16_MAX
    return float(int(x))
