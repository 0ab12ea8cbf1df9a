"""The pilot's game pad, with the thesis's four modes (sec. 6.2, fig. 6.2).

The dead-man switch (L1, pressure sensitive on the PS3 pad) selects the mode:

- **fail safe** (released): all input blocked; the command is thrust 0.
- **manual** (half pressed): the sticks give roll and pitch angles, yaw rate and thrust,
  scaled by the options; the thrust may fall at most ``thrust_drop_per_s`` per second, so a
  novice who cuts the throttle still leaves the vehicle enough power to stabilise itself.
- **altitude hold** (fully pressed, no valid pose): the vehicle holds its altitude; the
  throttle stick moves the target altitude up or down.
- **autonomous** (fully pressed, a valid 6D pose): the position controller flies to the goal;
  the sticks move the goal, and the triangle and circle buttons step between waypoints.

Trim: the D-pad nudges the roll/pitch trim, square sets it to the present stick angles (hover
by hand, then press), R1 resets it. The trim is added to manual setpoints.

:class:`JoystickModes` is a pure state machine (``update(JoystickInput) -> JoystickCommand``),
testable without a pad. :class:`PygameJoystick` reads a real pad with ``pygame`` (optional).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from nanoflie.core.config import bounded
from nanoflie.core.messages import Setpoint
from nanoflie.hardware._optional import require

Mode = Literal["failsafe", "manual", "altitude_hold", "autonomous"]
BUTTONS = ("set_trim", "reset_trim", "next_waypoint", "prev_waypoint",
           "trim_up", "trim_down", "trim_left", "trim_right")


@dataclass(frozen=True, slots=True)
class JoystickInput:
    """One reading of the pad: sticks in [-1, 1] (+ right, + up), throttle in [0, 1],
    the dead-man pressure in [0, 1], and the buttons held down."""

    t: float
    roll: float = 0.0
    pitch: float = 0.0  # + stick forward: nose down, fly forward (cflib convention)
    yaw: float = 0.0  # + right: clockwise
    throttle: float = 0.0
    deadman: float = 0.0
    buttons: frozenset[str] = frozenset()


@dataclass(frozen=True, slots=True)
class JoystickCommand:
    t: float
    mode: Mode
    setpoint: Setpoint | None  # manual and fail safe; None when the autopilot flies
    altitude_rate_m_s: float = 0.0  # altitude hold: move the target altitude
    goal_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  # autonomous: move goal
    goal_yawrate_deg_s: float = 0.0
    waypoint_step: int = 0  # +1 next, -1 previous (on the press)
    trim_deg: tuple[float, float] = (0.0, 0.0)  # roll, pitch


@dataclass(frozen=True)
class JoystickOptions:
    half_press: float = bounded(0.15, 0.0, 1.0, "dead-man pressure that selects manual")
    full_press: float = bounded(0.9, 0.0, 1.0, "pressure that selects hold / autonomous")
    deadzone: float = bounded(0.05, 0.0, 0.5, "stick travel ignored around the centre")
    max_angle_deg: float = bounded(15.0, 0.0, 45.0, "roll/pitch at full stick")
    max_yawrate_deg_s: float = bounded(120.0, 0.0, 720.0)
    min_thrust: int = bounded(10001, 0, 65535, "thrust just above the stick's deadzone")
    max_thrust: int = bounded(60000, 0, 65535)
    thrust_drop_per_s: float = bounded(30000.0, 0.0, 1e7, "0 disables the limit")
    max_climb_m_s: float = bounded(0.5, 0.0, 5.0, "altitude hold: target rate at full stick")
    max_goal_speed_m_s: float = bounded(0.5, 0.0, 5.0, "autonomous: goal speed at full stick")
    trim_step_deg: float = bounded(0.25, 0.0, 5.0, "per D-pad press")


def apply_deadzone(x: float, deadzone: float) -> float:
    """0 inside the deadzone, rescaled to reach +/-1 at full travel outside it; clipped."""
    x = max(-1.0, min(1.0, x))
    if abs(x) <= deadzone:
        return 0.0
    sign = 1.0 if x > 0 else -1.0
    return sign * (abs(x) - deadzone) / (1.0 - deadzone)


def select_mode(deadman: float, pose_valid: bool, opts: JoystickOptions) -> Mode:
    if deadman >= opts.full_press:
        return "autonomous" if pose_valid else "altitude_hold"
    if deadman >= opts.half_press:
        return "manual"
    return "failsafe"


class JoystickModes:
    """The mode state machine; call :meth:`update` at the pad's rate (100 Hz in the thesis)."""

    def __init__(self, options: JoystickOptions | None = None):
        self.options = options or JoystickOptions()
        self.mode: Mode = "failsafe"
        self.trim_roll_deg = 0.0
        self.trim_pitch_deg = 0.0
        self._thrust = 0.0
        self._last_t: float | None = None
        self._held: frozenset[str] = frozenset()

    def update(self, inp: JoystickInput, pose_valid: bool = False) -> JoystickCommand:
        o = self.options
        dt = 0.0 if self._last_t is None else max(0.0, inp.t - self._last_t)
        self._last_t = inp.t
        pressed = inp.buttons - self._held  # rising edges only
        self._held = inp.buttons
        mode = select_mode(inp.deadman, pose_valid, o)
        roll = apply_deadzone(inp.roll, o.deadzone) * o.max_angle_deg
        pitch = apply_deadzone(inp.pitch, o.deadzone) * o.max_angle_deg
        self._update_trim(pressed, roll, pitch)
        trim = (self.trim_roll_deg, self.trim_pitch_deg)
        yaw = apply_deadzone(inp.yaw, o.deadzone)
        self.mode = mode
        if mode == "failsafe":
            self._thrust = 0.0
            return JoystickCommand(inp.t, mode, Setpoint(inp.t, 0.0, 0.0, 0.0, 0), trim_deg=trim)
        if mode == "manual":
            thrust = self._manual_thrust(inp.throttle, dt)
            sp = Setpoint(inp.t, roll + trim[0], pitch + trim[1], yaw * o.max_yawrate_deg_s,
                          int(round(thrust)))
            return JoystickCommand(inp.t, mode, sp, trim_deg=trim)
        self._thrust = 0.0  # leaving the autopilot for manual starts from the stick
        climb = apply_deadzone(2.0 * inp.throttle - 1.0, o.deadzone)
        if mode == "altitude_hold":
            return JoystickCommand(inp.t, mode, None, altitude_rate_m_s=climb * o.max_climb_m_s,
                                   trim_deg=trim)
        step = int("next_waypoint" in pressed) - int("prev_waypoint" in pressed)
        v = o.max_goal_speed_m_s
        # stick forward flies +x, stick right flies -y (body Y is left), throttle climbs
        goal_v = (apply_deadzone(inp.pitch, o.deadzone) * v,
                  -apply_deadzone(inp.roll, o.deadzone) * v, climb * v)
        return JoystickCommand(inp.t, mode, None, goal_velocity_m_s=goal_v,
                               goal_yawrate_deg_s=-yaw * o.max_yawrate_deg_s,
                               waypoint_step=step, trim_deg=trim)

    def _manual_thrust(self, throttle: float, dt: float) -> float:
        o = self.options
        a = max(0.0, min(1.0, throttle))
        if a <= o.deadzone:
            wanted = 0.0
        else:
            frac = (a - o.deadzone) / (1.0 - o.deadzone)
            wanted = o.min_thrust + frac * (o.max_thrust - o.min_thrust)
        if o.thrust_drop_per_s > 0.0 and wanted < self._thrust:
            wanted = max(wanted, self._thrust - o.thrust_drop_per_s * dt)
        self._thrust = wanted
        return wanted

    def _update_trim(self, pressed: frozenset[str], roll: float, pitch: float) -> None:
        o = self.options
        if "reset_trim" in pressed:
            self.trim_roll_deg = self.trim_pitch_deg = 0.0
        if "set_trim" in pressed:
            self.trim_roll_deg += roll
            self.trim_pitch_deg += pitch
        step = o.trim_step_deg
        self.trim_roll_deg += step * (int("trim_right" in pressed) - int("trim_left" in pressed))
        self.trim_pitch_deg += step * (int("trim_up" in pressed) - int("trim_down" in pressed))


# -- the pygame reader ----------------------------------------------------------------------


@dataclass(frozen=True)
class PadMapping:
    """pygame (SDL) indices; the defaults fit a PS3 pad on Linux."""

    roll_axis: int = 3  # right stick x
    pitch_axis: int = 4  # right stick y (SDL: + down)
    yaw_axis: int = 0  # left stick x
    throttle_axis: int = 1  # left stick y (SDL: + down)
    deadman_button: int = 4  # L1: digital on SDL; held = half press (manual)
    autopilot_button: int = 6  # L2 held with L1 = full press (hold / autonomous)
    buttons: dict[str, int] = field(default_factory=lambda: {
        "set_trim": 3, "reset_trim": 5, "next_waypoint": 2, "prev_waypoint": 1,
        "trim_up": 13, "trim_down": 14, "trim_left": 15, "trim_right": 16,
    })


class PygameJoystick:
    """Reads a pad with pygame and turns it into :class:`JoystickInput` readings."""

    def __init__(self, index: int = 0, mapping: PadMapping | None = None,
                 clock: Callable[[], float] = time.monotonic):
        pygame = require("pygame", "pygame", "the joystick")
        self._pg = pygame
        self.mapping = mapping or PadMapping()
        self._clock = clock
        pygame.display.init()  # the event pump needs the video subsystem (headless is fine)
        pygame.joystick.init()
        count = pygame.joystick.get_count()
        if index >= count:
            from nanoflie.core.errors import LinkError

            raise LinkError(f"joystick {index} not found ({count} connected); plug it in or "
                            "pair it, then check `ls /dev/input/js*`")
        self._js = pygame.joystick.Joystick(index)
        self._js.init()

    def read(self) -> JoystickInput:
        self._pg.event.pump()
        js, m = self._js, self.mapping

        def axis(i: int) -> float:
            return float(js.get_axis(i)) if i < js.get_numaxes() else 0.0

        def button(i: int) -> bool:
            return i < js.get_numbuttons() and bool(js.get_button(i))

        deadman = 0.0
        if button(m.deadman_button):
            deadman = 1.0 if button(m.autopilot_button) else 0.5
        held = frozenset(name for name, i in m.buttons.items() if button(i))
        return JoystickInput(self._clock(), axis(m.roll_axis), -axis(m.pitch_axis),
                             axis(m.yaw_axis), max(0.0, -axis(m.throttle_axis)), deadman, held)

    def close(self) -> None:
        self._js.quit()
        self._pg.joystick.quit()
