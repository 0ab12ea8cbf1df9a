"""Same-step autoreset on the native vector env: a masked ``FlightVectorEnv.reset`` and the
stable-baselines3 adapter in ``examples/sb3_vector.py`` follow the single env bit for bit."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import nanoflie.envs  # noqa: F401  (registers the envs)

pytestmark = pytest.mark.system

N = 2
CONFIG = {"episode_s": 0.5}  # 25 steps: truncations within a few dozen steps


def _vec_and_singles():
    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=N, vectorization_mode="vector_entry_point", config=CONFIG
    )
    singles = [gymnasium.make("nanoflie/Hover-v0", config=CONFIG).unwrapped for _ in range(N)]
    return vec, singles


def _adapter_module():
    pytest.importorskip("stable_baselines3")
    path = Path(__file__).resolve().parents[2] / "examples" / "sb3_vector.py"
    spec = importlib.util.spec_from_file_location("nanoflie_example_sb3_vector", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_masked_reset_resets_now_and_cancels_the_pending_autoreset():
    vec, singles = _vec_and_singles()
    obs, _ = vec.reset(seed=7)
    for i, e in enumerate(singles):
        assert np.array_equal(obs[i], e.reset(seed=7 + i)[0])
    a = vec.unwrapped.hover_action.astype(np.float32)
    for _ in range(25):  # to the time limit on both rows
        obs, rew, term, trunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            o, r, t, tr, _ = e.step(a[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and (term[i], trunc[i]) == (t, tr)
    assert trunc.all() and not term.any()
    before = obs.copy()
    got, infos = vec.reset(options={"reset_mask": np.array([False, True])})
    assert got.shape == (2, 26) and np.array_equal(got[1], singles[1].reset()[0])
    assert np.array_equal(got[0], before[0])  # row 0 untouched, its autoreset still pending
    assert infos["_t"].tolist() == [False, True]  # the infos speak of the reset row only
    # row 0 autoresets on this step (reward 0); row 1 was reset already, so it steps
    obs, rew, term, trunc, _ = vec.step(a)
    assert np.array_equal(obs[0], singles[0].reset()[0]) and rew[0] == 0.0
    o, r, _, _, _ = singles[1].step(a[1])
    assert np.array_equal(obs[1], o) and rew[1] == r and rew[1] != 0.0


def test_adapter_is_same_step_autoreset_with_terminal_observation():
    mod = _adapter_module()
    vec, singles = _vec_and_singles()
    venv = mod.SB3VectorEnv(vec)
    venv.seed(3)
    obs = venv.reset()
    assert np.array_equal(obs, np.array([e.reset(seed=3 + i)[0] for i, e in enumerate(singles)]))
    rng = np.random.default_rng(0)
    ends = 0
    for k in range(60):
        a = (vec.unwrapped.hover_action + 0.3 * rng.standard_normal((N, 4))).astype(np.float32)
        obs, rew, done, infos = venv.step(a)
        assert len(infos) == N and obs.shape == (N, 26)
        for i, e in enumerate(singles):
            o, r, t, tr, info = e.step(a[i])
            assert rew[i] == np.float32(r) and done[i] == (t or tr), (k, i)
            assert infos[i]["TimeLimit.truncated"] == (tr and not t)
            assert infos[i]["t"] == info["t"]
            if t or tr:
                ends += 1
                assert np.array_equal(infos[i]["terminal_observation"], o)
                o, _ = e.reset()  # the same step: obs is already the reset one
            else:
                assert "terminal_observation" not in infos[i]
            assert np.array_equal(obs[i], o), (k, i)
    assert ends >= 4  # two episodes per row at least
    assert venv.get_attr("control_dt") == [singles[0].control_dt] * N
    venv.close()


def test_a_reset_mask_of_the_wrong_shape_or_type_is_an_error():
    vec, _ = _vec_and_singles()
    vec.reset(seed=0)
    for bad in (np.array([True]), np.array([1, 0]), np.array([[True, False]])):
        with pytest.raises(ValueError, match="reset_mask"):
            vec.reset(options={"reset_mask": bad})


def test_adapter_refuses_a_vector_env_that_is_not_a_flight_vector_env():
    mod = _adapter_module()
    sync = gymnasium.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    with pytest.raises(TypeError, match="FlightVectorEnv"):
        mod.SB3VectorEnv(sync)
