"""Options of nanoflie.firmware, apart from the implementations."""

from __future__ import annotations

from dataclasses import dataclass

#: The firmware rate loop (the rate PIDs and the mixer) of each profile, Hz.
RATE_LOOP_HZ: dict[str, float] = {"cf1_2014": 500.0, "cf2": 500.0}


@dataclass(frozen=True)
class CommanderOptions:
    stabilize_timeout_s: float = 0.5
    shutdown_timeout_s: float = 2.0


@dataclass(frozen=True)
class GyroBiasOptions:
    window: int = 128
    max_variance_deg2_s2: float = 0.05  # per axis, over the window
