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

from dataclasses import dataclass

from nanoflie.messages import Setpoint
from nanoflie.sim.firmware.stabilizer import AttitudeCommand

THRUST_MIN = 1000
THRUST_MAX = 60000


@dataclass(frozen=True)
class CommanderOptions:
    stabilize_timeout_s: float = 0.5
    shutdown_timeout_s: float = 2.0


class Commander:
    def __init__(self, options: CommanderOptions | None = None):
        self.options = options or CommanderOptions()
        self.thrust_locked = True
        self._last_t: float | None = None
        self._wire = (0.0, 0.0, 0.0, 0)
        self.watchdog_state = "inactive"  # inactive | active | levelled | shutdown

    def receive_wire(
        self, t: float, roll: float, pitch_wire: float, yawrate: float, thrust: int
    ) -> None:
        """A 3:0 packet as it arrives: ``pitch_wire`` is already negated by cflib."""
        if not all(map(_finite, (roll, pitch_wire, yawrate))):
            return  # the firmware would fly NaN; we drop the packet instead
        thrust = int(thrust) & 0xFFFF
        if self.thrust_locked and thrust == 0:
            self.thrust_locked = False
        self._wire = (roll, pitch_wire, yawrate, thrust)
        self._last_t = t

    def receive(self, sp: Setpoint, t: float | None = None) -> None:
        """A setpoint in cflib's user convention (as ``commander.send_setpoint`` takes it)."""
        self.receive_wire(
            sp.t if t is None else t, sp.roll_deg, -sp.pitch_deg, sp.yawrate_deg_s, sp.thrust
        )

    def command(self, t: float) -> AttitudeCommand:
        """The stabiliser's view of the current setpoint at time ``t``."""
        if self._last_t is None:
            self.watchdog_state = "inactive"
            return AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        age = t - self._last_t
        roll, pitch, yawrate, thrust = self._wire
        if age > self.options.shutdown_timeout_s:
            self.watchdog_state = "shutdown"
            self.thrust_locked = True
            return AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        if age > self.options.stabilize_timeout_s:
            self.watchdog_state = "levelled"
            roll = pitch = yawrate = 0.0
        else:
            self.watchdog_state = "active"
        if self.thrust_locked or thrust < THRUST_MIN:
            thrust = 0
        elif thrust > THRUST_MAX:
            thrust = THRUST_MAX
        # pitch_wire is -user_pitch: +user pitch (nose down) -> firmware pitch negative (nose down).
        return AttitudeCommand(roll, pitch, -yawrate, float(thrust))


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")
