"""The observation vector of the envs and the two pose sources that fill its pose part.

The layout (:data:`OBS_FIELDS`) is the single definition the space is built from; the env
docstrings spell it out as a table, and a contract test checks the two agree.

Pose sources (``observation_source=``):

- ``ideal``: the true pose and velocity at the end of the step.
- ``mocap``: :class:`~nanoflie.sim.mocap.MocapSource` samples the truth at its rate with its
  noise and lag; the observation holds the latest sample that has *arrived*, and the
  velocity is the finite difference of the last two arrived samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from nanoflie.sim.mocap import MocapOptions, MocapSource

G = 9.80665
GYRO_FULL_SCALE_RAD_S = math.radians(2000.0)  # MPU-6050 at +/-2000 deg/s
ACC_FULL_SCALE_M_S2 = 16.0 * G  # MPU-6050 at +/-16 g
POS_BOUND_M = 20.0
VEL_BOUND_M_S = 20.0


@dataclass(frozen=True)
class ObsField:
    name: str
    size: int
    unit: str
    frame: str
    low: float
    high: float


OBS_FIELDS: tuple[ObsField, ...] = (
    ObsField("p_BinW", 3, "m", "W", -POS_BOUND_M, POS_BOUND_M),
    ObsField("v_BinW", 3, "m/s", "W", -VEL_BOUND_M_S, VEL_BOUND_M_S),
    ObsField("q_WtoB_wxyz", 4, "1", "W to B", -1.0, 1.0),
    ObsField("gyro_B", 3, "rad/s", "B", -GYRO_FULL_SCALE_RAD_S, GYRO_FULL_SCALE_RAD_S),
    ObsField("acc_B", 3, "m/s^2", "B", -ACC_FULL_SCALE_M_S2, ACC_FULL_SCALE_M_S2),
    ObsField("attitude_rpy_onboard", 3, "rad", "W to B", -math.pi, math.pi),
    ObsField("goal_p_BinW", 3, "m", "W", -POS_BOUND_M, POS_BOUND_M),
    ObsField("goal_v_BinW", 3, "m/s", "W", -VEL_BOUND_M_S, VEL_BOUND_M_S),
    ObsField("goal_yaw", 1, "rad", "W", -math.pi, math.pi),
)
OBS_SIZE = sum(f.size for f in OBS_FIELDS)


def obs_bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = np.concatenate([np.full(f.size, f.low) for f in OBS_FIELDS]).astype(np.float32)
    hi = np.concatenate([np.full(f.size, f.high) for f in OBS_FIELDS]).astype(np.float32)
    return lo, hi


def observation_space() -> spaces.Box:
    lo, hi = obs_bounds()
    return spaces.Box(lo, hi, dtype=np.float32)


def obs_slice(name: str) -> slice:
    """Where field ``name`` sits in the observation vector."""
    i = 0
    for f in OBS_FIELDS:
        if f.name == name:
            return slice(i, i + f.size)
        i += f.size
    names = ", ".join(f.name for f in OBS_FIELDS)
    raise KeyError(f"no observation field {name!r}; fields: {names}")


class IdealPose:
    """The true state, read after each step."""

    name = "ideal"

    def __init__(self, vehicle):
        self._v = vehicle
        self._d = vehicle.data
        self._qa = vehicle._qadr
        self._va = vehicle._vadr

    def advance(self, t_end: float) -> None:
        self._v.step_until(t_end)

    def pose(self) -> list[float]:
        """p_BinW, v_BinW, q_WtoB_wxyz as ten floats."""
        qa, va = self._qa, self._va
        d = self._d
        qpos = d.qpos
        p = qpos[qa : qa + 3].tolist()
        q = qpos[qa + 3 : qa + 7].tolist()
        return p + d.qvel[va : va + 3].tolist() + q


class MocapPose:
    """Mocap samples on the sim clock; the latest arrived one, and a differenced velocity."""

    name = "mocap"

    def __init__(self, vehicle, options: MocapOptions, rng: np.random.Generator):
        self._v = vehicle
        d, qa, va = vehicle.data, vehicle._qadr, vehicle._vadr

        def truth() -> tuple[float, np.ndarray, np.ndarray]:
            return vehicle.t, d.qpos[qa : qa + 3].copy(), d.qpos[qa + 3 : qa + 7].copy()

        self.source = MocapSource(options, rng, truth)
        # Primed with the initial state: the mocap was streaming before the episode began.
        self._p = d.qpos[qa : qa + 3].tolist()
        self._q = d.qpos[qa + 3 : qa + 7].tolist()
        self._vel = d.qvel[va : va + 3].tolist()
        self._t: float | None = None

    def advance(self, t_end: float) -> None:
        veh, src = self._v, self.source
        dt = veh.dt
        while True:
            t = veh.t
            if t >= src.next_sample_t - 1e-9:
                src.sample()
            for pose in src.poses(t):
                self._take(pose.t, pose.p_BinW, pose.q_WtoB_wxyz)
            if t >= t_end - 1e-9:
                return
            t_next = min(src.next_sample_t, src.next_arrival_t(), t_end)
            steps = max(1, int(math.ceil((t_next - t) / dt - 1e-6)))
            veh.step_until(t + steps * dt)

    def _take(self, t: float, p: np.ndarray, q: np.ndarray) -> None:
        p_new = p.tolist()
        if self._t is not None and t > self._t:
            inv = 1.0 / (t - self._t)
            self._vel = [(a - b) * inv for a, b in zip(p_new, self._p, strict=True)]
        self._t = t
        self._p = p_new
        self._q = q.tolist()

    def pose(self) -> list[float]:
        return self._p + self._vel + self._q
