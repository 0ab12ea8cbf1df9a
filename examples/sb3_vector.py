"""A stable-baselines3 ``VecEnv`` over nanoflie's native Gymnasium vector env.

Gymnasium 1.x vector envs (:class:`~nanoflie.envs.vector.FlightVectorEnv` among them) autoreset
on the *next* step: the step that ends an episode returns its last observation, and the step
after it returns the reset observation with reward 0. stable-baselines3 expects the *same*
step: the returned observation is already the reset one, the last one is in
``infos[i]["terminal_observation"]``, and ``infos[i]["TimeLimit.truncated"]`` says whether the
episode ended on its time limit rather than a crash. :class:`SB3VectorEnv` does that
translation by resetting the ended envs at once through
``FlightVectorEnv.reset(options={"reset_mask": done})``, so the vector env never sees a pending
autoreset.

Usage (the ``rl`` extra and a CPU torch; see ``examples/train_ppo.py``)::

    vec = gymnasium.make_vec("nanoflie/Hover-v0", num_envs=32,
                             vectorization_mode="vector_entry_point", physics="freeflight")
    venv = VecMonitor(SB3VectorEnv(vec))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from nanoflie.envs.vector import FlightVectorEnv


def infos_to_list(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's dict of arrays (with ``_key`` masks) as one dict per env."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        rows = range(n) if mask is None else np.flatnonzero(mask).tolist()
        for i in rows:
            out[i][key] = value[i]
    return out


class SB3VectorEnv(VecEnv):
    """Same-step autoreset view of a next-step autoreset ``FlightVectorEnv`` (module doc)."""

    def __init__(self, vec_env):
        self.vec = vec_env
        self.inner = vec_env.unwrapped
        if not isinstance(self.inner, FlightVectorEnv):
            raise TypeError(
                f"{type(self.inner).__name__} is not a FlightVectorEnv: the adapter needs its "
                "partial reset (options['reset_mask']) to cancel the pending autoreset"
            )
        super().__init__(
            vec_env.num_envs, vec_env.single_observation_space, vec_env.single_action_space
        )
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0] if self._options[0] else None
        obs, infos = self.vec.reset(seed=seeds, options=options)
        self.reset_infos = infos_to_list(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, term, trunc, infos = self.vec.step(self._actions)
        done = term | trunc
        out = infos_to_list(infos, self.num_envs)
        for i in range(self.num_envs):
            out[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        rows = np.flatnonzero(done)
        if len(rows):
            for i in rows.tolist():
                out[i]["terminal_observation"] = obs[i].copy()
            obs, reset_infos = self.vec.reset(options={"reset_mask": done})
            per_env = infos_to_list(reset_infos, self.num_envs)
            for i in rows.tolist():
                self.reset_infos[i] = per_env[i]
        return obs, reward.astype(np.float32), done, out

    def close(self) -> None:
        self.vec.close()

    # -- the attribute plumbing SB3 asks of a VecEnv: forwarded to the single envs ----------
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.inner.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.inner.envs[i], attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [
            getattr(self.inner.envs[i], method_name)(*args, **kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
