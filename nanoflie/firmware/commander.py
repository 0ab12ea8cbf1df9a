"""The firmware's RPYT commander (``crtp_commander_rpyt.c``, ``commander.c``).

It takes setpoints as cflib sends them and applies the firmware's semantics:
- thrust under 1000 reads as 0 and is capped at 60000;
- thrust lock: thrust stays 0 after start-up until a setpoint with thrust 0 arrives;
- watchdog: 500 ms without a setpoint levels the vehicle (roll = pitch = yaw rate = 0),
  2000 ms cuts the thrust and re-engages the thrust lock.
cflib negates pitch on the wire; the firmware's internal pitch is +nose up, so a user's
+pitch (nose down) arrives as a negative wire value and is used as is. The firmware negates
the yaw rate: the user's +yawrate is clockwise, the stabiliser's is counter-clockwise.
"""

from __future__ import annotations

import numpy as np

from nanoflie.core.messages import Setpoint
from nanoflie.firmware.options import CommanderOptions
from nanoflie.firmware.stabilizer import AttitudeCommand

THRUST_MIN = 1000
THRUST_MAX = 60000




_WATCHDOG = ("inactive", "active", "levelled", "shutdown")


class Commander:
    """The commander; its state lives in the float array ``s`` (see below) so that a compiled
    loop (:mod:`nanoflie.sim.fast_step`) can step it in place.

    ``s``: has a setpoint (0/1), its arrival time, roll, wire pitch, yaw rate, thrust, thrust
    locked (0/1), watchdog state (index into ``inactive, active, levelled, shutdown``); the
    layout ``C_*`` of :mod:`nanoflie.sim.airframe_kernels`.
    """

    def __init__(self, options: CommanderOptions | None = None):
        self.options = options or CommanderOptions()
        self.s = np.zeros(8)
        self.s[6] = 1.0  # thrust locked until a setpoint with thrust 0 arrives

    # -- the state, by name ---------------------------------------------------------------
    @property
    def thrust_locked(self) -> bool:
        return self.s[6] != 0.0

    @thrust_locked.setter
    def thrust_locked(self, locked: bool) -> None:
        self.s[6] = 1.0 if locked else 0.0

    @property
    def _last_t(self) -> float | None:
        s = self.s
        return float(s[1]) if s[0] != 0.0 else None

    @_last_t.setter
    def _last_t(self, t: float | None) -> None:
        self.s[0:2] = (0.0, 0.0) if t is None else (1.0, t)

    @property
    def _wire(self) -> tuple[float, float, float, int]:
        roll, pitch, yawrate, thrust = self.s[2:6].tolist()
        return roll, pitch, yawrate, int(thrust)

    @_wire.setter
    def _wire(self, wire: tuple[float, float, float, int]) -> None:
        self.s[2:6] = wire

    @property
    def watchdog_state(self) -> str:
        return _WATCHDOG[int(self.s[7])]

    @watchdog_state.setter
    def watchdog_state(self, state: str) -> None:
        self.s[7] = _WATCHDOG.index(state)

    # -- packets in, the stabiliser's command out -----------------------------------------
    def receive_wire(
        self, t: float, roll: float, pitch_wire: float, yawrate: float, thrust: int
    ) -> None:
        """A 3:0 packet as it arrives: ``pitch_wire`` is already negated by cflib."""
        if not all(map(_finite, (roll, pitch_wire, yawrate))):
            return  # the firmware would fly NaN; we drop the packet instead
        thrust = int(thrust) & 0xFFFF
        s = self.s
        if s[6] != 0.0 and thrust == 0:
            s[6] = 0.0
        s[0:6] = (1.0, t, roll, pitch_wire, yawrate, thrust)

    def receive(self, sp: Setpoint, t: float | None = None) -> None:
        """A setpoint in cflib's user convention (as ``commander.send_setpoint`` takes it)."""
        self.receive_wire(
            sp.t if t is None else t, sp.roll_deg, -sp.pitch_deg, sp.yawrate_deg_s, sp.thrust
        )

    def command(self, t: float) -> AttitudeCommand:
        """The stabiliser's view of the current setpoint at time ``t``."""
        s = self.s
        if s[0] == 0.0:
            s[7] = 0.0  # inactive
            return AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        last_t, roll, pitch, yawrate, thrust = s[1:6].tolist()
        age = t - last_t
        if age > self.options.shutdown_timeout_s:
            s[7] = 3.0  # shutdown
            s[6] = 1.0
            return AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        if age > self.options.stabilize_timeout_s:
            s[7] = 2.0  # levelled
            roll = pitch = yawrate = 0.0
        else:
            s[7] = 1.0  # active
        if s[6] != 0.0 or thrust < THRUST_MIN:
            thrust = 0
        elif thrust > THRUST_MAX:
            thrust = THRUST_MAX
        # pitch_wire is -user_pitch: +user pitch (nose down) -> firmware pitch negative (nose down).
        return AttitudeCommand(roll, pitch, -yawrate, float(thrust))


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")
