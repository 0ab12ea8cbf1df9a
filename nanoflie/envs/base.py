"""The env: stepping, the control clock, observation and rendering; the task does the rest.

Each ``step`` applies the action at the current time, advances physics and firmware by one
control period (``1 / control_hz``; physics, IMU, fusion and the PIDs run at their own rates
underneath) and then asks the task for the goal, the reward and the crash test. The world is
built once, on the first ``reset``; later resets only reset the state (see ``airborne``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from nanoflie.envs import actions as act
from nanoflie.envs.airborne import (
    StartState,
    VehicleFactory,
    prime_commander,
    sample_params,
    sample_start,
    spawn_streams,
)
from nanoflie.envs.observations import (
    IdealPose,
    MocapPose,
    obs_bounds,
    observation,
    observation_space,
)
from nanoflie.envs.options import (
    ACTION_LEVELS,
    OBSERVATION_SOURCES,
    RENDER_CAMERAS,
    EnvOptions,
    RandomizationOptions,
    StartOptions,
    check_choice,
    load_env_options,
)
from nanoflie.envs.tasks import GoalState, Task, crash_reason, shaped_reward
from nanoflie.sim.onboard_tick import V_ACC, V_EULER, V_GYRO

# The firmware's gyro, accelerometer and attitude lie side by side; the env reads all nine at once.
if (V_ACC, V_EULER) != (V_GYRO + 3, V_GYRO + 6):
    raise ImportError("nanoflie.sim.onboard_tick: gyro, acc and euler are no longer adjacent")


class FlightEnv(gym.Env):
    """Base class of the nanoflie envs; see :class:`~nanoflie.envs.hover.HoverEnv` for the spec."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    task_class: type[Task] = Task

    def __init__(
        self,
        action_level: str = "setpoint",
        observation_source: str = "ideal",
        render_mode: str | None = None,
        render_camera: str = "chase",
        config: EnvOptions | Mapping[str, Any] | None = None,
        physics: str | None = None,
    ):
        self.action_level = check_choice("action_level", action_level, ACTION_LEVELS)
        self.observation_source = check_choice(
            "observation_source", observation_source, OBSERVATION_SOURCES
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not supported; allowed: rgb_array, None"
            )
        self.render_mode = render_mode
        self.render_camera = check_choice("render_camera", render_camera, RENDER_CAMERAS)
        self.options = load_env_options(config, physics)
        o = self.options
        self.metadata = {**self.metadata, "render_fps": int(round(o.control_hz))}
        self.action_space = act.action_space()
        self.observation_space = observation_space()
        self._lo, self._hi = obs_bounds()
        self.control_dt = 1.0 / o.control_hz
        self._n_steps = max(1, int(round(o.episode_s * o.control_hz)))
        self.task = self.task_class(o)
        self._factory: VehicleFactory | None = None
        self._renderer = None
        self.vehicle = None
        self._pose = None
        self._goal: GoalState | None = None
        self._k = 0

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        o = self.options
        rand = _override(RandomizationOptions, o.randomization, options.pop("randomization", None))
        start_opts = _override(StartOptions, o.start, options.pop("start", None))
        start_p = options.pop("start_p_BinW", None)
        if options:
            raise ValueError(
                f"unknown reset option(s) {sorted(options)}; allowed: randomization, start, "
                "start_p_BinW"
            )
        if self._factory is None:
            self._factory = VehicleFactory(o)
        centre, yaw = self.task.reset(rng)
        start = sample_start(rng, centre, yaw, start_opts)
        if start_p is not None:
            p = [float(x) for x in start_p]
            start = StartState((p[0], p[1], p[2]), start.q_WtoB_wxyz, start.v_BinW, start.omega_B)
        params = sample_params(rng, rand, o)
        streams = spawn_streams(rng)
        veh, hover_pwm = self._factory.reset(start, params, streams)
        if not o.keep_telemetry:
            # The env reads the vehicle's state directly; unread telemetry would only pile up
            # in the downlink queue. The radio load (and so the latency) stays as configured.
            veh.stop_telemetry()
        self.vehicle = veh
        self.params = params
        self._hover_pwm = hover_pwm
        self._setup_actuation(veh, hover_pwm)
        if self.observation_source == "mocap":
            from dataclasses import replace

            mo = replace(o.mocap, lag_s=params.mocap_lag_s, noise_std_m=params.mocap_noise_m)
            self._pose = MocapPose(veh, mo, streams.pose)
        else:
            self._pose = IdealPose(veh)
        self._k = 0
        self._bind_state(veh)
        self._set_goal(self.task.goal(0.0))
        return self._observe(), self._info(veh.t, None, self._qpos[:3].tolist())

    def step(self, action):
        veh = self.vehicle
        if veh is None:
            raise ResetNeeded("call reset() before step()")
        a = act.clip_action(action)
        self._actuate(veh.t, a)
        self._k += 1
        self._pose.advance(self._k * self.control_dt)
        t = veh.t
        p, q, v, w = self._true_state()
        task = self.task
        crash = crash_reason(p, q, veh.ncon, self._room_lo, self._room_hi, task.crash_options)
        bonus = task.update(t, p, self.control_dt)
        self._set_goal(task.goal(t))
        reward = shaped_reward(p, v, w, self._goal, a, task.reward_options) + bonus
        terminated = crash is not None
        if terminated:
            reward -= task.reward_options.crash_penalty
        truncated = not terminated and self._k >= self._n_steps
        return self._observe(), reward, terminated, truncated, self._info(t, crash, p)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.vehicle is None:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            import mujoco

            w = self._factory.world
            o = self.options
            self._renderer = mujoco.Renderer(w.model, o.render_height, o.render_width)
        self._renderer.update_scene(self.vehicle.data, camera=self.render_camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- internals ---------------------------------------------------------------------------
    def _actuate(self, t: float, a: list[float]) -> None:
        """The clipped action to the vehicle, at the action level: a radio packet or motor PWMs."""
        level, lim = self.action_level, self.options.actions
        if level == "setpoint":
            self.vehicle.send_setpoint(act.setpoint_from_action(t, a, lim))
        elif level == "rates":
            self.vehicle.send_setpoint(act.rate_packet_from_action(t, a, lim))
        else:
            self.vehicle.hold_motors(act.pwm_from_action(a, lim))

    def _setup_actuation(self, veh, hover_pwm: float) -> None:
        """The level's command mode; hover to start: held motors, or a primed commander."""
        veh.set_command_mode(act.COMMAND_MODE[self.action_level])
        if self.action_level == "motors":
            veh.hold_motors((int(hover_pwm),) * 4)
        else:
            prime_commander(veh, hover_pwm)

    @property
    def goal(self) -> GoalState:
        return self._goal

    @property
    def hover_action(self) -> np.ndarray:
        """The action that holds the initial hover (level attitude, hover thrust)."""
        lim = self.options.actions
        if self.action_level == "motors":
            return np.full(4, act.unit_from_pwm(self._hover_pwm, lim), dtype=np.float32)
        thrust = self._hover_pwm
        if self.vehicle.profile.battery_compensation:
            thrust *= self.vehicle.battery.vbat / 4.2
        return np.array([0.0, 0.0, 0.0, act.unit_from_thrust(thrust, lim)], dtype=np.float32)

    def _bind_state(self, veh) -> None:
        """What step() reads, bound once per episode: views of the body's qpos and qvel in the
        airframe's ``MjData`` (what ``vehicle.truth()`` copies; never ``vehicle.data``, which
        would bring MuJoCo's derived data up to date), the firmware's variables, the room."""
        d, w = veh.airframe.data, veh.world
        qa, va = w.qpos_adr, w.qvel_adr
        self._qpos = d.qpos[qa : qa + 7]  # p_BinW, q_WtoB_wxyz
        self._qvel = d.qvel[va : va + 6]  # v_BinW, omega_B
        self._onboard = veh.firmware.state[V_GYRO : V_EULER + 3]  # gyro, acc, euler (9)
        self._room_lo, self._room_hi = w.bounds_lo.tolist(), w.bounds_hi.tolist()

    def _true_state(self) -> tuple[list[float], list[float], list[float], list[float]]:
        """p_BinW, q_WtoB_wxyz, v_BinW, omega_B now, as lists (what vehicle.truth() holds)."""
        qp = self._qpos.tolist()
        qv = self._qvel.tolist()
        return qp[:3], qp[3:], qv[:3], qv[3:]

    def _set_goal(self, goal: GoalState) -> None:
        """The task's goal; its seven observation values are rebuilt only when it changes."""
        if goal is not self._goal:
            self._goal = goal
            gp, gv = goal.p_BinW, goal.v_BinW
            self._goal_obs = np.array([gp[0], gp[1], gp[2], gv[0], gv[1], gv[2], goal.yaw_rad])

    def _observe(self) -> np.ndarray:
        """The pose source's ten values, then the onboard IMU and attitude, then the goal."""
        pq, v = self._pose.observed(self._qpos, self._qvel)
        return observation(pq, v, self._onboard, self._goal_obs, self._lo, self._hi)

    def _info(self, t: float, crash: str | None, p: list[float]) -> dict[str, Any]:
        """t, the crash reason ("" if none), the true position and its distance to the goal."""
        info = {
            "t": t,
            "crash": crash or "",
            "p_BinW": np.array(p),
            "error_m": math.dist(p, self._goal.p_BinW),
        }
        extra = self.task.info()
        if extra:
            info.update(extra)
        return info


def _override(cls, base, value):
    """Per-episode options: ``value`` (an instance or a partial mapping) over ``base``."""
    if value is None:
        return base
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise ValueError(
            f"expected a mapping or {cls.__name__} for this reset option, got {value!r}"
        )
    from dataclasses import asdict

    from nanoflie.core.config import from_dict

    return from_dict(cls, {**asdict(base), **value}, key="reset options")
