"""Physical constants and unit factors, each spelled once for the whole package.

Gravity is the standard acceleration (CGPM 1901, ISO 80000-3): the simulated world, the
accelerometer's g unit, the firmware's thrust ratio and every estimator that removes gravity
use this one value.
"""

from __future__ import annotations

import math

__all__ = ["GRAVITY_M_S2", "DEG_PER_RAD", "RAD_PER_DEG"]

GRAVITY_M_S2 = 9.80665
"""Standard gravity, m/s^2; also the size of the accelerometer's g unit."""

DEG_PER_RAD = 180.0 / math.pi
"""Degrees in a radian: ``angle_deg = angle_rad * DEG_PER_RAD``."""

RAD_PER_DEG = math.pi / 180.0
"""Radians in a degree: ``angle_rad = angle_deg * RAD_PER_DEG``."""
