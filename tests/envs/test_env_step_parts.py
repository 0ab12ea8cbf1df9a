"""The env step's parts against their plain definitions: the action clip, the compiled
observation and the crash test's room check, value for value (bit for bit where it matters)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nanoflie.core.constants import GRAVITY_M_S2, RAD_PER_DEG
from nanoflie.envs.actions import clip_action
from nanoflie.envs.observations import OBS_SIZE, obs_bounds, observation
from nanoflie.envs.options import CrashOptions
from nanoflie.envs.tasks import crash_reason

pytestmark = pytest.mark.unit

SPECIAL = [0.0, -0.0, 1.0, -1.0, 1.5, -1.5, math.nan, math.inf, -math.inf, 1e-300, 0.999]


def _clip_reference(action) -> list[float]:
    return [min(1.0, max(-1.0, float(x))) for x in action]


def _same(a: list[float], b: list[float]) -> bool:
    return len(a) == len(b) and all(
        type(x) is type(y) and math.copysign(1.0, x) == math.copysign(1.0, y) and x == y
        for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64, None])
def test_clip_action_equals_the_plain_clip(dtype):
    rng = np.random.default_rng(0)
    for _ in range(200):
        vals = rng.choice(SPECIAL, 4).tolist() if rng.random() < 0.5 else rng.normal(0, 1.5, 4)
        if dtype is None:
            action = list(vals)  # a plain list
        elif dtype is np.int64:
            action = np.nan_to_num(np.asarray(vals, dtype=float)).clip(-3, 3).astype(dtype)
        else:
            action = np.asarray(vals, dtype=dtype)
        assert _same(clip_action(action), _clip_reference(action)), action


def _observation_reference(pq, v, onboard, goal, lo, hi) -> np.ndarray:
    g0, g1, g2, a0, a1, a2, r, p, y = onboard.tolist()
    vals = pq[:3].tolist() + v[:3].tolist() + pq[3:7].tolist() + [
        g0 * RAD_PER_DEG, g1 * RAD_PER_DEG, g2 * RAD_PER_DEG,
        a0 * GRAVITY_M_S2, a1 * GRAVITY_M_S2, a2 * GRAVITY_M_S2,
        r * RAD_PER_DEG, -p * RAD_PER_DEG, y * RAD_PER_DEG,
    ] + goal.tolist()  # fmt: skip
    obs = np.array(vals, dtype=np.float32)
    np.maximum(obs, lo, out=obs)
    np.minimum(obs, hi, out=obs)
    return obs


def test_observation_kernel_is_the_list_build_bit_for_bit():
    rng = np.random.default_rng(1)
    lo, hi = obs_bounds()
    for k in range(300):
        scale = 10.0 ** rng.uniform(-3, 3)
        pq = rng.normal(0, scale, 7)
        v = rng.normal(0, scale, 6)
        onboard = rng.normal(0, 100 * scale, 9)
        goal = rng.normal(0, scale, 7)
        if k % 10 == 0:
            pq[k % 7] = math.nan
            onboard[k % 9] = -math.inf
        got = observation(pq, v, onboard, goal, lo, hi)
        want = _observation_reference(pq, v, onboard, goal, lo, hi)
        assert got.dtype == np.float32 and got.shape == (OBS_SIZE,)
        assert got.tobytes() == want.tobytes()


def test_crash_reason_room_check_lists_and_arrays():
    lo, hi = np.array([-3.9, -2.9, 0.0]), np.array([3.9, 2.9, 3.4])
    q = [1.0, 0.0, 0.0, 0.0]
    opts = CrashOptions()
    rng = np.random.default_rng(2)
    for p in rng.uniform(-5, 5, (500, 3)).tolist() + [[3.9, 2.9, 3.4], [-3.9, 0.0, 1.0]]:
        a = crash_reason(p, q, 0, lo, hi, opts)
        assert a == crash_reason(p, q, 0, lo.tolist(), hi.tolist(), opts)
        outside = [i for i in range(3) if p[i] < lo[i] or p[i] > hi[i]]
        if outside:
            assert a is not None and a.startswith(f"left the room in {'xyz'[outside[0]]}")
        else:
            assert a is None or not a.startswith("left the room")
