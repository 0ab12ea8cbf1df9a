"""The Crazyflie X mixer (thesis eq. 5.3-5.6, firmware ``power_distribution``).

Motor numbering: M1 front-right and M3 rear-left spin CCW; M2 rear-right and M4 front-left
spin CW. With the legacy quad-X formula, r = roll/2 and p = pitch/2:
m1 = T - r + p + y, m2 = T - r - p - y, m3 = T + r - p + y, m4 = T + r + p - y.
"""

from __future__ import annotations

from typing import Literal

from nanoflie.core.jit import njit

PWM_MAX = 65535

SaturationMode = Literal["clamp", "shift"]


def mix_x(
    thrust: float, roll: float, pitch: float, yaw: float, saturation: SaturationMode = "clamp"
) -> tuple[int, int, int, int]:
    """Mix thrust and the rate controller's roll, pitch and yaw outputs into four PWMs.

    ``clamp`` (2014 firmware) clamps each motor on its own; ``shift`` (current firmware)
    subtracts the excess over 65535 from all four, keeping the attitude authority.
    """
    return mix_kernel(float(thrust), float(roll), float(pitch), float(yaw), saturation == "shift")


@njit
def mix_kernel(
    thrust: float, roll: float, pitch: float, yaw: float, shift: bool
) -> tuple[int, int, int, int]:
    """:func:`mix_x` with the saturation mode as a flag (the compiled loop's entry)."""
    r = roll / 2.0
    p = pitch / 2.0
    m1 = thrust - r + p + yaw
    m2 = thrust - r - p - yaw
    m3 = thrust + r - p + yaw
    m4 = thrust + r + p - yaw
    if shift:
        top = max(m1, m2, m3, m4)
        if top > PWM_MAX:
            excess = top - PWM_MAX
            m1 -= excess
            m2 -= excess
            m3 -= excess
            m4 -= excess
    return (_limit(m1), _limit(m2), _limit(m3), _limit(m4))


@njit
def _limit(x: float) -> int:
    if x <= 0.0:
        return 0
    if x >= PWM_MAX:
        return PWM_MAX
    return int(x)
