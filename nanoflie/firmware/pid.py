"""The Crazyflie firmware PID (``src/utils/src/pid.c``), as a small pure step function.

e = desired - measured; P = kp e; the integral accumulates e dt and is clamped to
+/- i_limit before it is multiplied by ki. The derivative is taken on the error
(2014 firmware, ``derivative="error"``) or on the negated measurement (current firmware,
``derivative="measurement"``), so setpoint steps do not kick the D term.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from nanoflie.core.jit import array_property, njit

DerivativeMode = Literal["error", "measurement"]


@dataclass(frozen=True, slots=True)
class PidGains:
    kp: float
    ki: float
    kd: float
    i_limit: float
    output_limit: float = 0.0  # 0 disables the output clamp


_FIELDS = ("integ", "prev_error", "prev_measured", "out_p", "out_i", "out_d")


class PidState:
    """Mutable state of one PID; ``reset`` matches the firmware's ``pidReset``.

    The state lives in a float64 array ``a`` (integ, prev_error, prev_measured, out_p, out_i,
    out_d, primed) so the compiled firmware loop updates it in place; pass ``a`` to share
    storage (a row of the cascade's state table).
    """

    __slots__ = ("a",)

    def __init__(self, a: np.ndarray | None = None):
        self.a = np.zeros(7) if a is None else a

    def reset(self) -> None:
        self.a[:] = 0.0

    @property
    def primed(self) -> bool:
        return bool(self.a[6])

    def __repr__(self) -> str:
        vals = ", ".join(f"{n}={float(v):g}" for n, v in zip(_FIELDS, self.a, strict=False))
        return f"PidState({vals}, primed={self.primed})"


for _i, _name in enumerate(_FIELDS):
    setattr(PidState, _name, array_property("a", _i))


@njit
def pid_kernel(
    st: np.ndarray,
    desired: float,
    measured: float,
    dt: float,
    kp: float,
    ki: float,
    kd: float,
    i_limit: float,
    output_limit: float,
    on_error: bool,
    error_given: bool,
    error: float,
) -> float:
    """The firmware PID on a state array (see :class:`PidState`); returns the output."""
    e = error if error_given else desired - measured
    integ = st[0] + e * dt
    if integ > i_limit:
        integ = i_limit
    elif integ < -i_limit:
        integ = -i_limit
    st[0] = integ
    if on_error:
        deriv = (e - st[1]) / dt
    else:
        deriv = -(measured - st[2]) / dt if st[6] != 0.0 else 0.0
    st[3] = kp * e
    st[4] = ki * integ
    st[5] = kd * deriv
    out = st[3] + st[4] + st[5]
    if output_limit > 0.0:
        if out > output_limit:
            out = output_limit
        elif out < -output_limit:
            out = -output_limit
    st[1] = e
    st[2] = measured
    st[6] = 1.0
    return out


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
    return pid_kernel(
        state.a,
        float(desired),
        float(measured),
        float(dt),
        gains.kp,
        gains.ki,
        gains.kd,
        gains.i_limit,
        gains.output_limit,
        derivative == "error",
        error is not None,
        0.0 if error is None else float(error),
    )


@njit
def wrap_deg(angle: float) -> float:
    """Wrap an angle in degrees to (-180, 180]."""
    a = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


INT16_MAX = 32767.0


@njit
def saturate_int16(x: float) -> float:
    """The firmware's ``saturateSignedInt16`` on a float output (kept as float)."""
    if x > INT16_MAX:
        return INT16_MAX
    if x < -INT16_MAX:
        return -INT16_MAX
    return float(int(x))
