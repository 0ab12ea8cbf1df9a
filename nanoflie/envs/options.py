"""Frozen options for the gymnasium environments: actions, start, crash, randomisation, reward.

Every limit, weight and range of the envs lives here; :func:`load_env_options` builds
:class:`EnvOptions` from a plain mapping (YAML) with the project's validation, so a bad key
gets a :class:`~nanoflie.core.errors.ScenarioError` naming it and the allowed values.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from nanoflie.core.config import bounded, from_dict
from nanoflie.sim.options import MocapOptions, VehicleOptions, WorldOptions, check_physics_dt

ActionLevel = Literal["setpoint", "rates", "motors"]
ObservationSource = Literal["ideal", "mocap"]
ACTION_LEVELS: tuple[str, ...] = ("setpoint", "rates", "motors")
OBSERVATION_SOURCES: tuple[str, ...] = ("ideal", "mocap")
RENDER_CAMERAS: tuple[str, ...] = ("chase", "cf/pal")


@dataclass(frozen=True)
class ActionLimits:
    """What the normalised action [-1, 1] maps to, per action level."""

    max_roll_deg: float = bounded(20.0, 0.0, 90.0, "setpoint: roll at |a| = 1")
    max_pitch_deg: float = bounded(20.0, 0.0, 90.0, "setpoint: pitch at |a| = 1")
    max_yawrate_deg_s: float = bounded(90.0, 0.0, 720.0, "setpoint and rates: yaw rate at |a| = 1")
    thrust_min_pwm: float = bounded(0.0, 0.0, 65535.0, "setpoint and rates: thrust at a = -1")
    thrust_max_pwm: float = bounded(60000.0, 0.0, 65535.0, "setpoint and rates: thrust at a = +1")
    max_rate_deg_s: float = bounded(200.0, 0.0, 2000.0, "rates: roll and pitch rate at |a| = 1")
    motor_pwm_max: float = bounded(65535.0, 0.0, 65535.0, "motors: PWM at a = +1 (a = -1 is 0)")


@dataclass(frozen=True)
class StartOptions:
    """The starting state: in the air, near the task's start point, hovering."""

    box_half_m: tuple[float, float, float] = (0.1, 0.1, 0.1)
    max_tilt_deg: float = bounded(3.0, 0.0, 45.0, "uniform roll and pitch")
    max_yaw_deg: float = bounded(10.0, 0.0, 180.0, "uniform yaw about the task's heading")
    max_speed_m_s: float = bounded(0.05, 0.0, 5.0, "uniform per axis")
    max_rate_deg_s: float = bounded(5.0, 0.0, 500.0, "uniform per body axis")


@dataclass(frozen=True)
class CrashOptions:
    """When an episode is terminated (a crash)."""

    max_tilt_deg: float = bounded(75.0, 5.0, 180.0)
    floor_z_m: float = bounded(0.03, 0.0, 1.0, "body z under this counts as floor contact")
    contact: bool = True  # any MuJoCo contact (floor, walls, furniture) is a crash


@dataclass(frozen=True)
class RandomizationOptions:
    """Uniform ranges (lo, hi) drawn per episode from ``np_random``.

    lo == hi fixes a value; None keeps the configured one (``vehicle.motors.time_constant_s``,
    ``mocap.lag_s``, ``mocap.noise_std_m``, ``vehicle.battery.initial_soc``). Scales multiply
    the model's mass (and inertia) and the motors' ``thrust_scale``.
    """

    mass_scale: tuple[float, float] = (1.0, 1.0)
    thrust_scale: tuple[float, float] = (1.0, 1.0)
    motor_time_constant_s: tuple[float, float] | None = None
    mocap_lag_s: tuple[float, float] | None = None
    mocap_noise_m: tuple[float, float] | None = None
    battery_soc: tuple[float, float] | None = None


@dataclass(frozen=True)
class RewardOptions:
    """reward = alive - pos |p - p_goal| - vel |v - v_goal| - rate |omega| - action |a|^2."""

    alive: float = bounded(1.0, 0.0, 100.0)
    pos_weight: float = bounded(1.0, 0.0, 100.0, "per metre")
    vel_weight: float = bounded(0.1, 0.0, 100.0, "per m/s")
    rate_weight: float = bounded(0.02, 0.0, 100.0, "per rad/s")
    action_weight: float = bounded(0.0, 0.0, 100.0, "per squared normalised action")
    crash_penalty: float = bounded(10.0, 0.0, 1e6, "subtracted once on termination")
    reach_bonus: float = bounded(5.0, 0.0, 1e6, "waypoints: added when a waypoint is reached")


@dataclass(frozen=True)
class HoverOptions:
    goal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    goal_yaw_deg: float = bounded(0.0, -180.0, 180.0)


@dataclass(frozen=True)
class WaypointsOptions:
    waypoints: tuple[tuple[float, float, float], ...] = (
        (0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.0), (0.0, 1.0, 1.0),
    )
    reach_radius_m: float = bounded(0.15, 0.01, 5.0)
    dwell_s: float = bounded(0.5, 0.0, 60.0, "time inside the radius before the next goal")
    loop: bool = True  # after the last waypoint, start again at the first
    random_count: int = bounded(0, 0, 64, "> 0: draw this many waypoints in the sample box")
    sample_lo: tuple[float, float, float] = (-1.0, -1.0, 0.5)
    sample_hi: tuple[float, float, float] = (1.0, 1.0, 1.5)


@dataclass(frozen=True)
class TrajectoryOptions:
    """Figure eight: p(t) = centre + (ax sin(w t + phi), ay sin(2 (w t + phi)), 0)."""

    centre: tuple[float, float, float] = (0.0, 0.0, 1.0)
    amplitude_x_m: float = bounded(1.0, 0.0, 5.0)
    amplitude_y_m: float = bounded(0.5, 0.0, 5.0)
    period_s: float = bounded(10.0, 0.5, 600.0)
    random_phase: bool = False


@dataclass(frozen=True)
class EnvOptions:
    control_hz: float = bounded(50.0, 1.0, 500.0, "env steps per simulated second")
    episode_s: float = bounded(10.0, 0.01, 3600.0, "truncation time limit")
    world: WorldOptions = field(
        default_factory=WorldOptions,
        metadata={
            "doc": "the env's world (room, physics_dt, contact_gate, physics); the start is "
            "the env's own (start, randomization), and physics is best set with the env's "
            "physics= keyword"
        },
    )
    vehicle: VehicleOptions = field(default_factory=VehicleOptions)
    mocap: MocapOptions = field(default_factory=MocapOptions)
    actions: ActionLimits = field(default_factory=ActionLimits)
    start: StartOptions = field(default_factory=StartOptions)
    crash: CrashOptions = field(default_factory=CrashOptions)
    randomization: RandomizationOptions = field(default_factory=RandomizationOptions)
    reward: RewardOptions = field(default_factory=RewardOptions)
    hover: HoverOptions = field(default_factory=HoverOptions)
    waypoints: WaypointsOptions = field(default_factory=WaypointsOptions)
    trajectory: TrajectoryOptions = field(default_factory=TrajectoryOptions)
    keep_telemetry: bool = False  # True: the vehicle queues telemetry (drain vehicle.telemetry())
    render_width: int = bounded(320, 16, 4096)
    render_height: int = bounded(240, 16, 4096)

    def __post_init__(self) -> None:
        w, default = self.world, WorldOptions()
        for name in ("start_p", "start_yaw_deg"):
            if getattr(w, name) != getattr(default, name):
                raise ValueError(
                    f"world.{name} does not apply to an env: its start is drawn at reset "
                    "(set start and randomization instead)"
                )
        check_physics_dt(w.physics_dt, self.vehicle.firmware)


PHYSICS = ("mujoco", "freeflight")


def load_env_options(
    config: EnvOptions | Mapping[str, Any] | None, physics: str | None = None
) -> EnvOptions:
    """``config`` as given (an :class:`EnvOptions`), or built from a mapping with validation,
    with the env's ``physics`` keyword (None: the config's ``world.physics``) applied."""
    if isinstance(config, EnvOptions):
        o = config
    else:
        o = from_dict(EnvOptions, config or {}, key="config")
    if physics is None:
        return o
    check_choice("physics", physics, PHYSICS)
    given = o.world.physics
    if given != WorldOptions().physics and given != physics:
        raise ValueError(
            f"physics={physics!r} disagrees with config world.physics={given!r}: set one of them"
        )
    return replace(o, world=replace(o.world, physics=physics))


def check_choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    """Raise a ValueError that lists the allowed values when ``value`` is not one of them."""
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not supported; allowed: {', '.join(allowed)}")
    return value
