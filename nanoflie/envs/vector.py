"""Native Gymnasium vector envs: N vehicles of one env stepped as a batch.

``gymnasium.make_vec("nanoflie/Hover-v0", num_envs=N, vectorization_mode="vector_entry_point")``
(also ``Waypoints-v0`` and ``Trajectory-v0``) returns a :class:`FlightVectorEnv`. Each of its N
envs is the single env (:class:`~nanoflie.envs.base.FlightEnv`) with the whole onboard stack,
and follows it bit for bit: the same seed gives the same observations, rewards and
terminations (``tests/envs/test_vector_env.py``). Autoreset is Gymnasium 1.x's
next-step mode, as ``SyncVectorEnv``'s default: the step after an episode ends returns that
env's reset observation with reward 0 and no termination or truncation.

The fast path (the stock ``cf1_2014`` firmware) keeps one MuJoCo model: the physics of all N
vehicles steps in ``mujoco.batch.Batch`` on a thread pool, and the 500 Hz firmware tick, the
uplink, the 100 Hz aerodynamics, battery and contact gate run for all N in one compiled call
per physics step (:mod:`~nanoflie.envs.vector_batch`). Observations and rewards are computed
for all N in numpy. Other firmware profiles, and ``keep_telemetry``, step N single envs, each
on its own world (correct, but no faster than N single envs).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from nanoflie.core.constants import GRAVITY_M_S2, RAD_PER_DEG
from nanoflie.envs.base import FlightEnv
from nanoflie.envs.hover import HoverEnv
from nanoflie.envs.observations import MocapPose
from nanoflie.envs.options import load_env_options
from nanoflie.envs.tasks import HoverTask, crash_reason
from nanoflie.envs.trajectory import TrajectoryEnv
from nanoflie.envs.waypoints import WaypointsEnv
from nanoflie.sim.onboard_tick import V_ACC, V_EULER, V_GYRO

FAST_PROFILES = ("cf1_2014",)


def slow_path_reason(options) -> str | None:
    """Why these env options cannot take the batched path, or None."""
    if options.vehicle.firmware not in FAST_PROFILES:
        return f"firmware profile {options.vehicle.firmware!r} (batched: {FAST_PROFILES})"
    if options.keep_telemetry:
        return "keep_telemetry (the batch sends no telemetry)"
    return None


class _Replay:
    """A vehicle stand-in for :class:`MocapPose`: the poses one period's physics recorded."""

    def __init__(self, dt: float, truth):
        self.dt = dt
        self.t = 0.0
        self._k = 0
        self._j = 0
        self._rec = None
        self._truth = truth

    def truth(self):
        return self._truth

    def begin(self, k0: int, rec: np.ndarray) -> None:
        self._k, self._j, self._rec = k0, 0, rec
        self.t = k0 * self.dt

    def step_until(self, t_end: float) -> None:
        n = int(round((t_end - self.t) / self.dt))
        self._j += n
        self._k += n
        self.t = self._k * self.dt

    def truth_pose(self):
        r = self._rec[self._j]
        return self.t, r[:3].copy(), r[3:7].copy()


class FlightVectorEnv(VectorEnv):
    """N envs of :attr:`env_class` (see the module docstring)."""

    env_class: type[FlightEnv] = FlightEnv
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        action_level: str = "setpoint",
        observation_source: str = "ideal",
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        nthread: int = 0,
        physics: str | None = None,
        **unknown: Any,
    ):
        if unknown:
            raise TypeError(
                f"unknown keyword(s) {sorted(unknown)} for {type(self).__name__}; allowed: "
                "num_envs, action_level, observation_source, config, render_mode, nthread, physics"
            )
        if render_mode is not None:
            raise ValueError("the vector envs do not render; use the single env for frames")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if physics is not None and physics not in ("mujoco", "freeflight", "jax"):
            raise ValueError(f"physics must be 'mujoco', 'freeflight' or 'jax', got {physics!r}")
        if physics == "jax":
            from nanoflie.sim.accel import require_jax

            require_jax()  # a clear error now, not at the first reset
        # The single envs fly "freeflight" where the batch runs JAX (the same free-flight step).
        single = "freeflight" if physics == "jax" else physics
        options = load_env_options(config, single)
        self.physics = physics or options.world.physics
        if slow_path_reason(options) is None:
            # The batch steps every row on its own physics path; the rows' envs only reset them,
            # on MuJoCo, as the reference world the batch falls back to near contacts.
            options = replace(options, world=replace(options.world, physics="mujoco"))
        self.num_envs = n = int(num_envs)
        self.envs = [
            self.env_class(action_level, observation_source, config=options) for _ in range(n)
        ]
        e0 = self.envs[0]
        self.options = o = e0.options
        self.action_level, self.observation_source = action_level, observation_source
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(e0.observation_space, n)
        self.action_space = batch_space(e0.action_space, n)
        self.control_dt = e0.control_dt
        self._n_steps = e0._n_steps
        self.slow_reason = slow_path_reason(o)
        self._nthread = nthread
        if self.physics == "jax" and self.slow_reason is not None:
            raise ValueError(
                f"physics='jax' needs the batched path; this env has {self.slow_reason}"
            )
        self._static_goal = isinstance(e0.task, HoverTask)
        self._level = ("setpoint", "rates", "motors").index(action_level)
        self._batch = None
        self._factory = None
        if self.slow_reason is None:
            from nanoflie.envs.airborne import VehicleFactory

            self._factory = VehicleFactory(o)
            for e in self.envs:
                e._factory = self._factory  # one world; each row's physics lives in the batch
        self._lo, self._hi = e0._lo, e0._hi
        self._ctrl_k = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._hover = np.zeros((n, 4), dtype=np.float32)
        self._mocap: list[MocapPose | None] = [None] * n
        self._replay: list[_Replay | None] = [None] * n
        self._obs = np.zeros((n,) + e0.observation_space.shape, dtype=np.float32)
        self._goal_p = np.zeros((n, 3))
        self._goal_v = np.zeros((n, 3))
        self._goal_yaw = np.zeros(n)

    @property
    def fast(self) -> bool:
        return self.slow_reason is None

    # -- reset --------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ):
        """Reset every env, or with ``options={"reset_mask": mask}`` (Gymnasium 1.1's partial
        reset) only the envs where the boolean ``mask`` is True; the others keep their state and
        their last observation. A masked reset cancels that env's pending autoreset, so an env
        ended by :meth:`step` and reset here is not reset again at the next step (same-step
        autoreset, as stable-baselines3's ``VecEnv`` expects). Seeds go to the envs they reset;
        without a seed an env goes on with its own generator, as an autoreset does."""
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        seeds = self._seeds(seed)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask).tolist():
            obs, info = self._reset_one(i, seeds[i], options or None)
            self._obs[i] = obs
            infos = self._add_info(infos, info, i)
        self._autoreset[mask] = False
        return self._obs.copy(), infos

    def _reset_mask(self, mask) -> np.ndarray:
        n = self.num_envs
        if mask is None:
            return np.ones(n, dtype=bool)
        m = np.asarray(mask)
        if m.shape != (n,) or m.dtype != np.bool_:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({n},), "
                f"got {m.dtype} {m.shape}"
            )
        return m

    def _seeds(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"{len(seeds)} seeds for {n} envs")
        return seeds

    def _reset_one(self, i: int, seed, options):
        e = self.envs[i]
        b = self._batch
        if b is not None:  # the shared model as this row's own: its contact switch
            self._factory.world.model.opt.disableflags = int(b.dflags[i, 0])
        obs, info = e.reset(seed=seed, options=options)
        self._ctrl_k[i] = 0
        self._hover[i] = e.hover_action
        if not self.fast:
            return obs, info
        veh = e.vehicle
        if b is None:
            from nanoflie.envs.vector_batch import VehicleBatch

            b = self._batch = VehicleBatch(
                self._factory.world,
                self.num_envs,
                veh,
                self.options,
                self.action_level,
                self.observation_source == "mocap",
                _randomised(self.options),
                self._nthread,
                self.physics,
            )
        b.load(i, veh)
        if self.observation_source == "mocap":
            src = e._pose.source
            self._replay[i] = rp = _Replay(b.dt, veh.truth())
            self._mocap[i] = MocapPose(rp, src.opts, src.rng)
        g = e.goal
        self._goal_p[i], self._goal_v[i], self._goal_yaw[i] = g.p_BinW, g.v_BinW, g.yaw_rad
        return obs, info

    # -- step ---------------------------------------------------------------------------------
    def step(self, actions):
        n = self.num_envs
        actions = np.asarray(actions, dtype=np.float64).reshape(n, 4)
        reward = np.zeros(n)
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        infos: dict[str, Any] = {}
        resets = np.flatnonzero(self._autoreset)
        for i in resets.tolist():
            obs, info = self._reset_one(i, None, None)
            self._obs[i] = obs
            infos = self._add_info(infos, info, i)
        live = ~self._autoreset
        if self.fast:
            infos = self._step_fast(actions, live, reward, term, trunc, infos)
        else:
            for i in np.flatnonzero(live).tolist():
                obs, reward[i], term[i], trunc[i], info = self.envs[i].step(actions[i])
                self._obs[i] = obs
                infos = self._add_info(infos, info, i)
        self._autoreset = term | trunc
        return self._obs.copy(), reward, term, trunc, infos

    def _step_fast(self, actions, live, reward, term, trunc, infos):
        b = self._batch
        a = np.where(np.isnan(actions), -1.0, np.clip(actions, -1.0, 1.0))
        dt, cdt = b.dt, self.control_dt
        t = b.k * dt
        b.send(live, a, self._level)
        self._ctrl_k[live] += 1
        x = (self._ctrl_k * cdt - t) / dt
        if self.observation_source == "mocap":
            steps = np.maximum(1, np.ceil(x - 1e-6)).astype(np.int64)
        else:
            steps = np.rint(x).astype(np.int64)
        steps[~live] = 0
        k0 = b.k.copy()
        b.advance(steps)
        return self._finish(np.flatnonzero(live), a, k0, steps, reward, term, trunc, infos)

    def _finish(self, idx, a, k0, steps, reward, term, trunc, infos):
        b = self._batch
        q = b.qpos
        t = b.k * b.dt
        ids = idx.tolist()
        poses = self._poses(ids, k0, steps) if self.observation_source == "mocap" else None
        lo, hi = self._factory.world.bounds_lo, self._factory.world.bounds_hi
        task0 = self.envs[0].task
        maybe = _crash_mask(q[idx], lo, hi, task0.crash_options, b.ncon_now()[idx])
        crash = np.full(len(idx), "", dtype=object)
        for j in np.flatnonzero(maybe).tolist():
            i = ids[j]
            p, qq = q[i, :3].tolist(), q[i, 3:7].tolist()
            reason = crash_reason(p, qq, int(b.ncon_now()[i]), lo, hi, task0.crash_options)
            crash[j] = reason or ""
        bonus = np.zeros(len(idx))
        extra: list[dict] = []
        if not self._static_goal:
            for j, i in enumerate(ids):
                e = self.envs[i]
                ti = float(t[i])
                bonus[j] = e.task.update(ti, q[i, :3].tolist(), self.control_dt)
                g = e._goal = e.task.goal(ti)
                self._goal_p[i], self._goal_v[i], self._goal_yaw[i] = g.p_BinW, g.v_BinW, g.yaw_rad
                extra.append(e.task.info())
        r = _shaped_rewards(
            q[idx, :3], b.qvel[idx], self._goal_p[idx], self._goal_v[idx], a[idx],
            task0.reward_options,
        ) + bonus  # fmt: skip
        dead = crash != ""
        r[dead] -= task0.reward_options.crash_penalty
        reward[idx] = r
        term[idx] = dead
        trunc[idx] = ~dead & (self._ctrl_k[idx] >= self._n_steps)
        self._observe(idx, poses)
        p = q[idx, :3].copy()
        e = p - self._goal_p[idx]
        vals = {
            "t": t[idx],
            "crash": crash,
            "p_BinW": p,
            "error_m": np.sqrt((e * e).sum(axis=1)),
        }
        for j, d in enumerate(extra):
            for key, v in d.items():
                vals.setdefault(key, np.zeros(len(idx), dtype=type(v)))[j] = v
        return _merge_infos(infos, vals, idx, self.num_envs)

    def _poses(self, ids, k0, steps) -> np.ndarray:
        """The mocap pose part of the observation, replayed over the recorded physics."""
        b = self._batch
        out = np.zeros((self.num_envs, 10))
        for i in ids:
            rp, mp = self._replay[i], self._mocap[i]
            rp.begin(int(k0[i]), b.rec[i, : int(steps[i]) + 1])
            mp.advance(int(self._ctrl_k[i]) * self.control_dt)
            if rp._j != int(steps[i]):
                raise RuntimeError("mocap replay out of step with the physics")
            out[i] = mp.pose()
        return out

    def _observe(self, idx: np.ndarray, poses) -> None:
        """:meth:`FlightEnv._observe` for the rows ``idx``."""
        b = self._batch
        V = b.V[idx]
        if poses is None:
            pose = np.concatenate([b.qpos[idx, :3], b.qvel[idx, :3], b.qpos[idx, 3:7]], axis=1)
        else:
            pose = poses[idx]
        e = V[:, V_EULER : V_EULER + 3]
        obs = np.concatenate(
            [
                pose,
                V[:, V_GYRO : V_GYRO + 3] * RAD_PER_DEG,
                V[:, V_ACC : V_ACC + 3] * GRAVITY_M_S2,
                e[:, :1] * RAD_PER_DEG,
                -e[:, 1:2] * RAD_PER_DEG,
                e[:, 2:3] * RAD_PER_DEG,
                self._goal_p[idx],
                self._goal_v[idx],
                self._goal_yaw[idx, None],
            ],
            axis=1,
        ).astype(np.float32)
        np.maximum(obs, self._lo, out=obs)
        np.minimum(obs, self._hi, out=obs)
        self._obs[idx] = obs

    @property
    def hover_action(self) -> np.ndarray:
        """Each env's hover action at its last reset, (N, 4)."""
        return self._hover.copy()

    def close_extras(self, **kwargs) -> None:
        for e in self.envs:
            e.close()
        self._batch = None


def _merge_infos(infos: dict, vals: dict, idx: np.ndarray, n: int) -> dict:
    """``VectorEnv._add_info`` for the rows ``idx`` at once (``vals[key][j]`` is row idx[j])."""
    for key, v in vals.items():
        if key not in infos:
            infos[key] = np.zeros((n,) + v.shape[1:], dtype=v.dtype)
            infos[f"_{key}"] = np.zeros(n, dtype=bool)
        elif infos[key].dtype != v.dtype and v.dtype == object:
            infos[key] = infos[key].astype(object)
        infos[key][idx] = v
        infos[f"_{key}"][idx] = True
    return infos


def _randomised(o) -> bool:
    """Whether the domain randomisation can give two episodes different model fields."""
    r = o.randomization
    tau = r.motor_time_constant_s
    return r.mass_scale[0] != r.mass_scale[1] or (tau is not None and tau[0] != tau[1])


def _crash_mask(q, lo, hi, opts, ncon) -> np.ndarray:
    """Rows that :func:`crash_reason` may call a crash (it decides; this only filters)."""
    p = q[:, :3]
    finite = np.isfinite(q.sum(axis=1))
    out = (p < lo).any(axis=1) | (p > hi).any(axis=1)
    up_z = 1.0 - 2.0 * (q[:, 4] * q[:, 4] + q[:, 5] * q[:, 5])
    out |= up_z < math.cos(math.radians(opts.max_tilt_deg)) + 1e-12
    out |= p[:, 2] < opts.floor_z_m + 1e-12
    if opts.contact:
        out |= ncon > 0
    return out | ~finite


def _shaped_rewards(p, qv, gp, gv, a, r) -> np.ndarray:
    """:func:`~nanoflie.envs.tasks.shaped_reward` for many rows, operation for operation."""
    e = p - gp
    v = qv[:, :3] - gv
    w = qv[:, 3:6]
    a2 = a[:, 0] ** 2 + a[:, 1] ** 2 + a[:, 2] ** 2 + a[:, 3] ** 2
    return (
        r.alive
        - r.pos_weight * np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2])
        - r.vel_weight * np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
        - r.rate_weight * np.sqrt(w[:, 0] * w[:, 0] + w[:, 1] * w[:, 1] + w[:, 2] * w[:, 2])
        - r.action_weight * a2
    )


class HoverVectorEnv(FlightVectorEnv):
    """``nanoflie/Hover-v0``, batched."""

    env_class = HoverEnv


class WaypointsVectorEnv(FlightVectorEnv):
    """``nanoflie/Waypoints-v0``, batched."""

    env_class = WaypointsEnv


class TrajectoryVectorEnv(FlightVectorEnv):
    """``nanoflie/Trajectory-v0``, batched."""

    env_class = TrajectoryEnv
