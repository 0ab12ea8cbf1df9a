"""Input guards for the cf2 port: what the simulator does where the C has no defined answer.

The firmware computes with whatever float arrives on the wire. Where that is well defined the
port does the same; where it is not, the port must still neither raise nor loop forever:

- a float-to-int conversion (``(int16_t)x``) is undefined in C for NaN and out-of-range
  values; the STM32's ``VCVT`` saturates and turns NaN into 0, and :func:`to_int` does the
  same (Python's ``int(nan)`` raises);
- ``capAngle`` loops ``angle -= 360`` until the angle is in range, which never ends for
  infinity or for a float32 above about 2**33 (subtracting 360 no longer changes it):
  :func:`wrap_deg` gives the loop's result where it ends and a bounded answer where it does not;
- a NaN or infinity in a setpoint, a high-level command or an external position would reach
  the controller or poison the Kalman state for good (the C has no check): the stack refuses
  it, and :func:`first_nonfinite` names the field that did it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from nanoflie.firmware.cf2.types import Setpoint

F = np.float32
INT16_MAX = 32767
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
_EXACT_WRAP_LIMIT = float(2**27)  # below, float32 ``a - 360`` is exact (the ulp divides 360)


def to_int(value: float, lo: int = INT32_MIN, hi: int = INT32_MAX) -> int:
    """``(int)value`` as the STM32 converts: toward zero, saturated to [lo, hi], NaN 0."""
    v = float(value)
    if v != v:
        return 0
    if v >= hi:
        return hi
    if v <= lo:
        return lo
    return int(v)


def wrap_deg(angle: np.float32) -> np.float32:
    """``capAngle`` (controller_pid.c): wrap float32 degrees into [-180, 180].

    Exactly the C loop's result where the loop ends; NaN stays NaN (the C returns it at once);
    infinity, on which the C loops forever, becomes NaN.
    """
    a = F(angle)
    if -180.0 <= a <= 180.0 or a != a:
        return a
    if not math.isfinite(float(a)):
        return F(math.nan)
    x = float(a)
    if abs(x) < _EXACT_WRAP_LIMIT:  # every float32 subtraction of 360 is exact here
        k = math.ceil((x - 180.0) / 360.0) if x > 180.0 else -math.ceil((-x - 180.0) / 360.0)
        return F(x - 360.0 * k)
    # Far out each subtraction rounds; the C would take millions of steps or never end.
    # Take the remainder of the exact value instead: bounded, in range, deterministic.
    return F(math.remainder(x, 360.0))


def first_nonfinite(named: Iterable[tuple[str, float | None]]) -> str | None:
    """The name of the first value that is NaN or infinite (``None`` values are skipped)."""
    for name, value in named:
        if value is not None and not math.isfinite(value):
            return name
    return None


def setpoint_fields(sp: Setpoint) -> list[tuple[str, float]]:
    """Every float of a setpoint, by its C name."""
    a, r, q = sp.attitude, sp.attitude_rate, sp.attitude_quaternion
    out = [("attitude.roll", a.roll), ("attitude.pitch", a.pitch), ("attitude.yaw", a.yaw),
           ("attitudeRate.roll", r.roll), ("attitudeRate.pitch", r.pitch),
           ("attitudeRate.yaw", r.yaw), ("attitudeQuaternion.x", q.x),
           ("attitudeQuaternion.y", q.y), ("attitudeQuaternion.z", q.z),
           ("attitudeQuaternion.w", q.w), ("thrust", sp.thrust)]
    for group, v in (("position", sp.position), ("velocity", sp.velocity),
                     ("acceleration", sp.acceleration), ("jerk", sp.jerk)):
        out += [(f"{group}.x", v.x), (f"{group}.y", v.y), (f"{group}.z", v.z)]
    return out


def setpoint_nonfinite(sp: Setpoint) -> str | None:
    """The first non-finite field of ``sp`` (its C name), or None when all are finite."""
    return first_nonfinite(setpoint_fields(sp))
