"""The current firmware's supervisor (``supervisor.c``, ``supervisor_state_machine.c``).

At 25 Hz it gathers condition bits (armed, flying, tumbled, the commander watchdog's warning
at 500 ms and timeout at 2000 ms, emergency stop, crashed, the pre-flight and landing
timeouts) and walks the firmware's state machine: the first matching transition of the
current state's list wins. The CF2 builds without ``CONFIG_MOTORS_REQUIRE_ARMING``, so it
auto-arms once the pre-flight checks pass. Motors may run only in the arming, ready, flying,
level-out and landed states; out of those the setpoint is replaced by the null setpoint.
An emergency stop (command, the stop param, or an expired emergency-stop watchdog) locks the
vehicle until reboot; a tumble in flight is a crash that needs a recover command.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import IntEnum

from nanoflie.firmware.cf2.types import SensorData, Setpoint, StabMode

SUPERVISOR_RATE_HZ = 25
COMMANDER_WDT_TIMEOUT_STABILIZE_MS = 500
COMMANDER_WDT_TIMEOUT_SHUTDOWN_MS = 2000
EMERGENCY_STOP_WATCHDOG_TIMEOUT_MS = 1000
IS_FLYING_HYSTERESIS_MS = 2000
AUTO_ARMING = True  # CONFIG_MOTORS_REQUIRE_ARMING is off on the CF2
# platform_defaults.h
TUMBLE_CHECK_ENABLE = 1
TUMBLE_ACCEPTED_TILT_ACCZ = 0.5
TUMBLE_ACCEPTED_TILT_TIME_MS = 1000
TUMBLE_ACCEPTED_UPSIDEDOWN_ACCZ = -0.2
TUMBLE_ACCEPTED_UPSIDEDOWN_TIME_MS = 100
PREFLIGHT_TIMEOUT_MS = 30000
LANDING_TIMEOUT_MS = 3000
ARMING_SPINUP_TIMEOUT_MS = 2000


class State(IntEnum):
    NOT_INITIALIZED = 0
    PRE_FLIGHT_CHECKS_NOT_PASSED = 1
    PRE_FLIGHT_CHECKS_PASSED = 2
    ARMING = 3
    READY_TO_FLY = 4
    FLYING = 5
    LANDED = 6
    RESET = 7
    WARNING_LEVEL_OUT = 8
    EXCEPT_FREE_FALL = 9
    LOCKED = 10
    CRASHED = 11


STATE_NAMES = (
    "Not initialized",
    "Pre-flight checks not passed",
    "Pre-flight checks passed",
    "Arming",
    "Ready to fly",
    "Flying",
    "Landed",
    "Reset",
    "Warning, level out",
    "Exception, free fall",
    "Locked",
    "Crashed",
)

# Condition bits (supervisor_state_machine.h).
ARMED = 1 << 0
IS_FLYING = 1 << 1
IS_TUMBLED = 1 << 2
WDT_WARNING = 1 << 3
WDT_TIMEOUT = 1 << 4
EMERGENCY_STOP = 1 << 5
CRASHED = 1 << 6
PREFLIGHT_TIMEOUT = 1 << 7
LANDING_TIMEOUT = 1 << 8
DECK_FAULT = 1 << 9
RPM_AT_ARMING_VALID = 1 << 10
SPINUP_TIMEOUT = 1 << 11
MOTORS_NOT_RESPONDING = 1 << 12

ALL, ANY, ALWAYS, NEVER = range(4)
# (new state, triggers, negated triggers, trigger combiner, blockers, negated blockers,
#  blocker combiner), per state, in the firmware's order.
_S = State
_TRANSITIONS: dict[State, tuple[tuple[State, int, int, int, int, int, int], ...]] = {
    _S.NOT_INITIALIZED: ((_S.PRE_FLIGHT_CHECKS_NOT_PASSED, 0, 0, ALWAYS, 0, 0, NEVER),),
    _S.PRE_FLIGHT_CHECKS_NOT_PASSED: (
        (_S.EXCEPT_FREE_FALL, EMERGENCY_STOP, 0, ANY, 0, 0, NEVER),
        (_S.PRE_FLIGHT_CHECKS_PASSED, 0, 0, ALWAYS, IS_TUMBLED | DECK_FAULT, 0, ANY),
    ),
    _S.PRE_FLIGHT_CHECKS_PASSED: (
        (_S.EXCEPT_FREE_FALL, EMERGENCY_STOP, 0, ANY, 0, 0, NEVER),
        (_S.PRE_FLIGHT_CHECKS_NOT_PASSED, IS_TUMBLED | DECK_FAULT, 0, ANY, 0, 0, NEVER),
        (_S.ARMING, ARMED, 0, ALL, IS_TUMBLED, 0, ANY),
    ),
    _S.ARMING: (
        (_S.EXCEPT_FREE_FALL, EMERGENCY_STOP, 0, ANY, 0, 0, NEVER),
        (_S.PRE_FLIGHT_CHECKS_NOT_PASSED, IS_TUMBLED | SPINUP_TIMEOUT, ARMED, ANY, 0, 0, NEVER),
        (_S.READY_TO_FLY, RPM_AT_ARMING_VALID, 0, ALL, 0, 0, NEVER),
    ),
    _S.READY_TO_FLY: (
        (_S.EXCEPT_FREE_FALL, EMERGENCY_STOP | MOTORS_NOT_RESPONDING, 0, ANY, 0, 0, NEVER),
        (
            _S.PRE_FLIGHT_CHECKS_NOT_PASSED,
            IS_TUMBLED | PREFLIGHT_TIMEOUT | DECK_FAULT,
            ARMED,
            ANY,
            0,
            0,
            NEVER,
        ),
        (_S.FLYING, IS_FLYING, 0, ALL, 0, 0, NEVER),
    ),
    _S.FLYING: (
        (
            _S.EXCEPT_FREE_FALL,
            WDT_TIMEOUT | EMERGENCY_STOP | DECK_FAULT | MOTORS_NOT_RESPONDING,
            0,
            ANY,
            0,
            0,
            NEVER,
        ),
        (_S.CRASHED, IS_TUMBLED, 0, ANY, 0, 0, NEVER),
        (_S.RESET, 0, ARMED, ALL, 0, 0, NEVER),
        (_S.WARNING_LEVEL_OUT, WDT_WARNING, 0, ALL, 0, 0, NEVER),
        (_S.LANDED, 0, IS_FLYING, ALL, 0, 0, NEVER),
    ),
    _S.LANDED: (
        (_S.RESET, LANDING_TIMEOUT, ARMED, ANY, 0, 0, NEVER),
        (_S.EXCEPT_FREE_FALL, MOTORS_NOT_RESPONDING, 0, ALL, 0, 0, NEVER),
        (_S.FLYING, IS_FLYING, 0, ALL, 0, 0, NEVER),
    ),
    _S.RESET: ((_S.PRE_FLIGHT_CHECKS_NOT_PASSED, 0, 0, ALWAYS, 0, 0, NEVER),),
    _S.WARNING_LEVEL_OUT: (
        (
            _S.EXCEPT_FREE_FALL,
            WDT_TIMEOUT | IS_TUMBLED | EMERGENCY_STOP | DECK_FAULT,
            0,
            ANY,
            0,
            0,
            NEVER,
        ),
        (_S.EXCEPT_FREE_FALL, MOTORS_NOT_RESPONDING, 0, ALL, 0, 0, NEVER),
        (_S.FLYING, 0, WDT_WARNING | WDT_TIMEOUT, ALL, 0, 0, NEVER),
    ),
    _S.EXCEPT_FREE_FALL: ((_S.LOCKED, 0, 0, ALWAYS, 0, 0, NEVER),),
    _S.LOCKED: ((_S.LOCKED, 0, 0, NEVER, 0, 0, ALWAYS),),
    _S.CRASHED: (
        (_S.PRE_FLIGHT_CHECKS_NOT_PASSED, 0, CRASHED | IS_TUMBLED, ALL, 0, 0, NEVER),
        (_S.LOCKED, EMERGENCY_STOP, 0, ALL, 0, 0, NEVER),
    ),
}

_CAN_FLY = (State.READY_TO_FLY, State.FLYING, State.WARNING_LEVEL_OUT, State.LANDED)
_MOTORS_ALLOWED = (State.ARMING, *_CAN_FLY)
_ARMED_STATES = (State.ARMING, *_CAN_FLY)


def _met(conditions: int, req: int, neg: int, combiner: int) -> bool:
    if combiner == ALL:
        return (~conditions & req) == 0 and (conditions & neg) == 0
    if combiner == ANY:
        return (conditions & req) != 0 or (~conditions & neg) != 0
    return combiner == ALWAYS


def next_state(state: State, conditions: int) -> State:
    """``supervisorStateUpdate``: the first valid transition of ``state``'s list, or stay."""
    for new, trig, ntrig, tcomb, block, nblock, bcomb in _TRANSITIONS[state]:
        if _met(conditions, trig, ntrig, tcomb) and not _met(conditions, block, nblock, bcomb):
            return new
    return state


class Supervisor:
    """``supervisor.c``. ``motor_ratios`` reads the four motor PWMs last set
    (``motorsGetRatio``); ``hl_bits`` the high-level commander's info bits (0x100..0x400);
    ``log`` prints to the console."""

    def __init__(
        self,
        motor_ratios: Callable[[], tuple[int, ...]],
        hl_bits: Callable[[], int],
        log: Callable[[str], None],
    ):
        self._motor_ratios, self._hl_bits, self._log = motor_ratios, hl_bits, log
        self.state = State.NOT_INITIALIZED
        self.can_fly = self.is_flying = self.is_tumbled = False
        self.is_arming_activated = self.is_crashed = False
        self.info = 0
        self.param_emergency_stop = 0  # stabilizer.stop
        self.emergency_stop_requested = False
        self.emergency_stop_watchdog_ms = 0
        self.tumble_check_enabled = TUMBLE_CHECK_ENABLE
        self.crash_detect_gs = 0.0  # CONFIG_SUPERVISOR_CRASH_DETECTION_G: off by default
        self.preflight_timeout_ms = PREFLIGHT_TIMEOUT_MS
        self.landing_timeout_ms = LANDING_TIMEOUT_MS
        self.spinup_timeout_ms = ARMING_SPINUP_TIMEOUT_MS
        self.acc_norm = 0.0
        self.conditions = 0
        self.info_dump = 0
        self._initial_tumble_ms = 0
        self._latest_thrust_ms = 0
        self._latest_arming_ms = 0
        self._latest_landing_ms = 0
        self._arming_start_ms = 0

    # -- requests (crtp_supervisor.c) ----------------------------------------------------------
    def request_arming(self, do_arm: bool) -> bool:
        if do_arm == self.is_arming_activated:
            return True
        if do_arm and self.state != State.PRE_FLIGHT_CHECKS_PASSED:
            return False
        self.is_arming_activated = do_arm
        return True

    def request_crash_recovery(self, do_recovery: bool) -> bool:
        if do_recovery and not self.is_crashed:
            return True
        if do_recovery and self.is_crashed and not self.is_tumbled:
            self.is_crashed = False
            return True
        if not do_recovery:
            self.is_crashed = True
            return True
        return False

    # -- the 25 Hz update ----------------------------------------------------------------------
    def update(self, now_ms: int, sensors: SensorData, setpoint: Setpoint, step: int) -> None:
        """``supervisorUpdate`` (runs when ``step`` is a 25 Hz step of the 1 kHz loop)."""
        if step % (1000 // SUPERVISOR_RATE_HZ) != 0:
            return
        conditions = self._conditions(now_ms, sensors, setpoint)
        new = next_state(self.state, conditions)
        if new != self.state:
            previous, self.state = self.state, new
            self._post_transition(previous, now_ms)
        self.conditions = conditions
        self._update_info(conditions)
        if self.info_dump:
            self.info_dump = 0
            self._log(f"SUP: Supervisor info ---\nSUP: State: {STATE_NAMES[self.state]}\n")

    def _conditions(self, now_ms: int, sensors: SensorData, setpoint: Setpoint) -> int:
        c = ARMED if self.is_arming_activated else 0
        if self._flying_check(now_ms):
            c |= IS_FLYING
        if self._tumbled_check(now_ms, sensors) and self.tumble_check_enabled:
            c |= IS_TUMBLED
        age = now_ms - setpoint.timestamp
        if age > COMMANDER_WDT_TIMEOUT_STABILIZE_MS:
            c |= WDT_WARNING
        if age > COMMANDER_WDT_TIMEOUT_SHUTDOWN_MS:
            c |= WDT_TIMEOUT
        wd = self.emergency_stop_watchdog_ms
        if wd > 0 and not now_ms < wd + EMERGENCY_STOP_WATCHDOG_TIMEOUT_MS:
            c |= EMERGENCY_STOP
        if self.emergency_stop_requested or self.param_emergency_stop:
            c |= EMERGENCY_STOP
        if self.is_crashed:
            c |= CRASHED
        if self.state == State.READY_TO_FLY and (
            now_ms - self._latest_arming_ms > self.preflight_timeout_ms
        ):
            c |= PREFLIGHT_TIMEOUT
        if self._latest_landing_ms and now_ms - self._latest_landing_ms > self.landing_timeout_ms:
            c |= LANDING_TIMEOUT
        c |= RPM_AT_ARMING_VALID  # brushed motors: no RPM check
        if self.state == State.ARMING and self._arming_start_ms:
            if now_ms - self._arming_start_ms > self.spinup_timeout_ms:
                c |= SPINUP_TIMEOUT
        return c

    def _flying_check(self, now_ms: int) -> bool:
        if any(r > 0 for r in self._motor_ratios()):  # idle thrust is 0 without arming
            self._latest_thrust_ms = now_ms
        return self._latest_thrust_ms != 0 and now_ms - self._latest_thrust_ms < (
            IS_FLYING_HYSTERESIS_MS
        )

    def _tumbled_check(self, now_ms: int, s: SensorData) -> bool:
        a = s.acc
        self.acc_norm = math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)
        if self.crash_detect_gs > 0.0 and abs(self.acc_norm - 1.0) > self.crash_detect_gs:
            self._log(f"SUP: Crash detected @ {self.acc_norm:.2f} Gs\n")
            return True
        if abs(a.x) < 0.1 and abs(a.y) < 0.1 and abs(a.z) < 0.1:
            self._initial_tumble_ms = 0  # free fall is a valid flight mode
        if a.z < TUMBLE_ACCEPTED_TILT_ACCZ:
            if self._initial_tumble_ms == 0:
                self._initial_tumble_ms = now_ms
            tumbled_ms = now_ms - self._initial_tumble_ms
            if a.z < TUMBLE_ACCEPTED_UPSIDEDOWN_ACCZ and tumbled_ms > (
                TUMBLE_ACCEPTED_UPSIDEDOWN_TIME_MS
            ):
                return True
            return tumbled_ms > TUMBLE_ACCEPTED_TILT_TIME_MS
        self._initial_tumble_ms = 0
        return False

    def _post_transition(self, previous: State, now_ms: int) -> None:
        new = self.state
        self._arming_start_ms = now_ms if new == State.ARMING else 0
        if new == State.READY_TO_FLY:
            if not AUTO_ARMING:
                self._log("SUP: Ready to fly\n")
            self._latest_arming_ms = now_ms
        if new == State.LANDED:
            self._latest_landing_ms = now_ms
        if new == State.EXCEPT_FREE_FALL:
            self._log("SUP: free falling!\n")
        if new == State.LOCKED:
            self._log("SUP: Locked, reboot required\n")
        if new == State.CRASHED:
            self._log("SUP: Crashed, recovery required\n")
            self.request_crash_recovery(False)
        if new not in _ARMED_STATES:
            self.request_arming(False)
        if AUTO_ARMING and new == State.PRE_FLIGHT_CHECKS_PASSED:
            self.request_arming(True)

    def _update_info(self, conditions: int) -> None:
        self.can_fly = self.state in _CAN_FLY
        self.is_flying = self.state in (State.FLYING, State.WARNING_LEVEL_OUT)
        self.is_tumbled = (conditions & IS_TUMBLED) != 0
        bits = 0x0001 if self.state == State.PRE_FLIGHT_CHECKS_PASSED else 0
        bits |= 0x0002 if self.is_arming_activated else 0
        bits |= 0x0004 if AUTO_ARMING else 0
        bits |= 0x0008 if self.can_fly else 0
        bits |= 0x0010 if self.is_flying else 0
        bits |= 0x0020 if self.is_tumbled else 0
        bits |= 0x0040 if self.state == State.LOCKED else 0
        bits |= 0x0080 if self.is_crashed else 0
        bits |= self._hl_bits()
        self.info = bits

    # -- what the stabilizer asks -----------------------------------------------------------
    def override_setpoint(self, sp: Setpoint) -> Setpoint:
        """``supervisorOverrideSetpoint``: level out, or the null setpoint where motors stop."""
        s = self.state
        if s in (State.ARMING, State.READY_TO_FLY, State.LANDED, State.FLYING):
            return sp
        if s == State.WARNING_LEVEL_OUT:
            m = sp.mode
            m.x = m.y = StabMode.DISABLE
            m.roll = m.pitch = StabMode.ABS
            m.yaw = StabMode.VELOCITY
            sp.attitude.roll = sp.attitude.pitch = 0.0
            sp.attitude_rate.yaw = 0.0
            return sp
        return Setpoint()

    def check_can_fly(self) -> bool:
        """``supervisorCanFly`` (refreshes ``can_fly`` as the firmware's does)."""
        self.can_fly = self.state in _CAN_FLY
        return self.can_fly

    @property
    def motors_allowed(self) -> bool:
        return self.state in _MOTORS_ALLOWED

    @property
    def is_locked(self) -> bool:
        return self.state == State.LOCKED
