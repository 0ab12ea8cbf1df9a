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

from nanoflie.core.constants import GRAVITY_M_S2, RAD_PER_DEG
from nanoflie.core.jit import njit
from nanoflie.sim.mocap import MocapSource
from nanoflie.sim.options import MocapOptions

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


@njit
def observation(pq, v, onboard, goal, lo, hi):  # pragma: no cover - compiled
    """The observation (float32, clipped to ``lo`` .. ``hi``), as in :data:`OBS_FIELDS`.

    ``pq``: p_BinW and q_WtoB_wxyz (7); ``v``: v_BinW (its first 3); ``onboard``: the
    firmware's gyro (deg/s), accelerometer (g) and roll, pitch (+nose up), yaw (deg); ``goal``:
    goal_p_BinW, goal_v_BinW, goal_yaw (7).
    """
    out = np.empty(OBS_SIZE, dtype=np.float32)
    for i in range(3):
        out[i] = pq[i]
        out[3 + i] = v[i]
        out[10 + i] = onboard[i] * RAD_PER_DEG
        out[13 + i] = onboard[3 + i] * GRAVITY_M_S2
    for i in range(4):
        out[6 + i] = pq[3 + i]
    out[16] = onboard[6] * RAD_PER_DEG
    out[17] = -onboard[7] * RAD_PER_DEG  # +nose down, as the setpoint's pitch
    out[18] = onboard[8] * RAD_PER_DEG
    for i in range(7):
        out[19 + i] = goal[i]
    for i in range(OBS_SIZE):
        if out[i] < lo[i]:
            out[i] = lo[i]
        elif out[i] > hi[i]:
            out[i] = hi[i]
    return out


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

    def observed(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose part of the observation from the body's qpos (7) and qvel: those."""
        return qpos, qvel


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
        """Step the vehicle to ``t_end``, stopping at each sample time to take the sample.

        A sample that arrives on the way is taken at the next stop: what the observation
        holds at ``t_end`` is the same, and the vehicle runs in fewer, longer intervals.
        """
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
            t_next = min(src.next_sample_t, t_end)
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

    def observed(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pose` as (p and q, v) arrays; the true ``qpos`` and ``qvel`` are not seen."""
        return np.array(self._p + self._q), np.array(self._vel)
