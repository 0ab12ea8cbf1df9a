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

from nanoflie.constants import GRAVITY_M_S2
from nanoflie.sim.mocap import MocapOptions, MocapSource

GYRO_FULL_SCALE_RAD_S = math.radians(2000.0)  # MPU-6050 at +/-2000 deg/s
ACC_FULL_SCALE_M_S2 = 16.0 * GRAVITY_M_S2  # MPU-6050 at +/-16 g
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

    def advance(self, t_end: float) -> None:
        self._v.step_until(t_end)

    def pose(self) -> list[float]:
        """p_BinW, v_BinW, q_WtoB_wxyz as ten floats."""
        s = self._v.truth()
        return s.p_BinW.tolist() + s.v_BinW.tolist() + s.q_WtoB_wxyz.tolist()


class MocapPose:
    """Mocap samples on the sim clock; the latest arrived one, and a differenced velocity."""

    name = "mocap"

    def __init__(self, vehicle, options: MocapOptions, rng: np.random.Generator):
        self._v = vehicle
        self.source = MocapSource(options, rng, vehicle.truth_pose)
        # Primed with the initial state: the mocap was streaming before the episode began.
        s = vehicle.truth()
        self._p = s.p_BinW.tolist()
        self._q = s.q_WtoB_wxyz.tolist()
        self._vel = s.v_BinW.tolist()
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
