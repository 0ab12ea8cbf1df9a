"""The native vector envs follow the single env bit for bit, with next-step autoreset."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.envs.options import load_env_options
from nanoflie.envs.vector import FlightVectorEnv, slow_path_reason

pytestmark = pytest.mark.system

N = 2


_ENVS: dict[str, tuple] = {}


def _make(env_id: str, **kw):
    """The vector env and its N single envs (kept: a seeded reset starts them afresh)."""
    key = f"{env_id}{sorted(kw.items())}"
    if key not in _ENVS:
        vec = gymnasium.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kw)
        _ENVS[key] = (vec, [gymnasium.make(env_id, **kw).unwrapped for _ in range(N)])
    return _ENVS[key]


def _compare(env_id: str, seed: int, steps: int, noise: float, **kw) -> tuple[int, int]:
    """Step both with the same actions; returns (terminations, truncations) seen."""
    vec, singles = _make(env_id, **kw)
    assert isinstance(vec.unwrapped, FlightVectorEnv) and vec.unwrapped.fast
    obs, _ = vec.reset(seed=seed)
    ref = np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(obs, ref)
    rng = np.random.default_rng(seed)
    done = np.zeros(N, dtype=bool)
    ends = [0, 0]
    for k in range(steps):
        a = (vec.unwrapped.hover_action + noise * rng.standard_normal((N, 4))).astype(np.float32)
        obs, rew, term, trunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            if done[i]:  # next-step autoreset: the reset observation, reward 0, no end
                o, _ = e.reset()
                r, t, tr = 0.0, False, False
            else:
                o, r, t, tr, _ = e.step(a[i])
            assert np.array_equal(obs[i], o), (seed, k, i)
            assert rew[i] == r and term[i] == t and trunc[i] == tr, (seed, k, i)
            done[i] = t or tr
            ends[0] += t
            ends[1] += tr
    return ends[0], ends[1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hover_bit_identical_to_the_single_env(seed):
    # 2 s episodes and a noisy policy: truncations, and crashes on some seeds, in 500 steps.
    terms, truncs = _compare("nanoflie/Hover-v0", seed, 500, 0.9, config={"episode_s": 2.0})
    assert terms + truncs >= 4


def test_waypoints_mocap_and_trajectory_rates_bit_identical():
    _compare(
        "nanoflie/Waypoints-v0", 3, 120, 0.2, observation_source="mocap", config={"episode_s": 1.0}
    )
    _compare("nanoflie/Trajectory-v0", 4, 120, 0.2, action_level="rates", config={"episode_s": 1.0})


def test_motors_level_bit_identical():
    _compare("nanoflie/Hover-v0", 5, 60, 0.05, action_level="motors", config={"episode_s": 0.5})


def test_make_vec_spaces_and_slow_path_choice():
    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=3, vectorization_mode="vector_entry_point"
    )
    assert vec.num_envs == 3
    assert vec.observation_space.shape == (3, 26)
    assert vec.action_space.shape == (3, 4)
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    vec.close()
    assert slow_path_reason(load_env_options(None)) is None
    cf2 = load_env_options({"vehicle": {"firmware": "cf2"}})
    assert "cf2" in slow_path_reason(cf2)
    assert "telemetry" in slow_path_reason(load_env_options({"keep_telemetry": True}))


def test_random_windows_draw_what_the_vehicle_draws():
    from dataclasses import replace

    from nanoflie.envs.vector_streams import DisturbanceWindows, ImuWindows
    from nanoflie.sim.aero import Disturbance
    from nanoflie.sim.options import DisturbanceOptions
    from nanoflie.sim.sensors.imu import ImuNoise
    from nanoflie.sim.sensors.options import ImuOptions

    # Frequent short gusts: the uniforms between the normal blocks matter; 9000 ticks cross
    # two of Disturbance's 4096-row blocks.
    o = replace(DisturbanceOptions(), gust_rate_hz=8.0, gust_duration_s=0.05)
    ref = Disturbance(o, np.random.default_rng(3), 0.01)
    win = DisturbanceWindows(2, 300)
    win.load(1, Disturbance(o, np.random.default_rng(3), 0.01))
    want, got = [], []
    for _ in range(9000):
        ref.step()
        want.append([*ref.wind_velocity(), *ref.torque])
        win.ensure(np.array([0, 3]))
        got.append(win.buf[1, win.pos[1]].copy())
        win.pos[1] += 1
    assert np.array_equal(np.array(want), np.array(got))
    assert np.abs(np.array(want)[:, :2]).max() > 0.3  # gusts did blow
    imu = ImuNoise(ImuOptions(), np.random.default_rng(4), 500.0)
    mine = ImuNoise(ImuOptions(), np.random.default_rng(4), 500.0)
    w = ImuWindows(1, 100)
    w.load(0, mine)
    rows = []
    for _ in range(5000):
        w.ensure(np.array([1]))
        rows.append(w.buf[0, w.pos[0]].copy())
        w.pos[0] += 1
    assert np.array_equal(np.array(rows), np.array([imu.next_row() for _ in range(5000)]))


def _flight(env_id: str, physics: str, seed: int, steps: int, **kw) -> np.ndarray:
    vec = gymnasium.make_vec(
        env_id, num_envs=N, vectorization_mode="vector_entry_point", physics=physics, **kw
    )
    vec.reset(seed=seed)
    hover = vec.unwrapped.hover_action
    rng = np.random.default_rng(seed)
    p = []
    for _ in range(steps):
        a = (hover + 0.05 * rng.standard_normal((N, 4))).astype(np.float32)
        _, _, term, trunc, info = vec.step(a)
        assert not (term | trunc).any()
        p.append(info["p_BinW"].copy())
    b = vec.unwrapped._batch
    assert (b.h[:, 4] != 0).all()  # the gate has the contacts off: free flight throughout
    vec.close()
    return np.array(p)


@pytest.mark.parametrize("env_id", ["nanoflie/Hover-v0", "nanoflie/Waypoints-v0"])
def test_freeflight_follows_mujoco(env_id):
    # 2 s of flight on both physics paths; the free-flight step is MuJoCo's without contacts
    # to rounding (about 1e-14 per step), and the closed loop keeps the difference small.
    cfg = {"episode_s": 3.0}
    ref = _flight(env_id, "mujoco", 7, 100, config=cfg)
    ff = _flight(env_id, "freeflight", 7, 100, config=cfg)
    diff = float(np.abs(ff - ref).max())
    print(f"{env_id}: largest position difference free flight vs MuJoCo {diff:.3g} m")
    assert np.abs(ref[-1] - ref[0]).max() > 1e-3  # the vehicles did move
    assert diff < 1e-6


def _rollout(n: int, steps: int, seed: int) -> list[np.ndarray]:
    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point",
        physics="freeflight", config={"episode_s": 1.0},
    )  # fmt: skip
    obs, _ = vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        a = (vec.unwrapped.hover_action + 0.9 * rng.standard_normal((n, 4))).astype(np.float32)
        obs, rew, term, trunc, _ = vec.step(a)
        out += [obs, rew, term, trunc]
    vec.close()
    return out


def test_rows_on_threads_equal_rows_on_one(monkeypatch):
    import nanoflie.envs.vector_batch as vb
    from nanoflie.core.jit import ENABLED, THREADS

    if not ENABLED or THREADS < 2:
        pytest.skip("needs numba with at least two threads")
    n = vb.PARALLEL_MIN_ROWS
    threads = _rollout(n, 80, 3)
    monkeypatch.setattr(vb, "PARALLEL_MIN_ROWS", 10**9)
    one = _rollout(n, 80, 3)
    assert any(np.any(x) for x in threads[3::4])  # some episodes ended (crashes, time limits)
    for a, b in zip(threads, one, strict=True):
        assert np.array_equal(a, b)
