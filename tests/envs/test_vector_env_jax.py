"""The vector env's JAX backend (``physics="jax"``) against its numba twin (``"freeflight"``).

The same seeds and actions on both; observations and rewards agree to float tolerance (XLA's
transcendental functions are not libm's), the episodes end on the same steps. JAX runs on the
CPU here; with a GPU installed it runs there, and these tests run there unchanged.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.sim import accel

pytestmark = pytest.mark.system

N = 3


def _pair(env_id: str, seed: int, steps: int, noise: float, **kw) -> dict:
    """Both physics paths on the same actions; the largest differences and the ends seen."""
    vecs = [
        gymnasium.make_vec(
            env_id, num_envs=N, vectorization_mode="vector_entry_point", physics=p, **kw
        )
        for p in ("freeflight", "jax")
    ]
    obs = [v.reset(seed=seed)[0] for v in vecs]
    assert np.array_equal(obs[0], obs[1])
    rng = np.random.default_rng(seed)
    hover = vecs[0].unwrapped.hover_action
    worst = {"obs": 0.0, "rew": 0.0, "ends": 0, "near_contact_steps": 0}
    for k in range(steps):
        a = (hover + noise * rng.standard_normal((N, 4))).astype(np.float32)
        r = [v.step(a) for v in vecs]
        (o0, r0, t0, tr0, _), (o1, r1, t1, tr1, _) = r
        assert np.array_equal(t0, t1) and np.array_equal(tr0, tr1), (seed, k)
        worst["obs"] = max(worst["obs"], float(np.abs(o0 - o1).max()))
        worst["rew"] = max(worst["rew"], float(np.abs(r0 - r1).max()))
        worst["ends"] += int((t0 | tr0).sum())
        worst["near_contact_steps"] += int((vecs[1].unwrapped._batch.h[:, 4] == 0).sum())
    for v in vecs:
        v.close()
    return worst


needs_jax = pytest.mark.skipif(not accel.available(), reason="JAX is not installed")


@needs_jax
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hover_jax_matches_freeflight(seed):
    # A noisy policy on 2 s episodes: time limits, crashes, and rows handed to MuJoCo near
    # the floor, in 500 steps.
    w = _pair("nanoflie/Hover-v0", seed, 500, 0.9, config={"episode_s": 2.0})
    print(f"seed {seed}: {w}")
    assert w["ends"] >= 4
    assert w["obs"] < 1e-4 and w["rew"] < 1e-9


@needs_jax
def test_waypoints_mocap_rates_and_motors_match():
    for env_id, kw in (
        ("nanoflie/Waypoints-v0", {"observation_source": "mocap"}),
        ("nanoflie/Trajectory-v0", {"action_level": "rates"}),
        ("nanoflie/Hover-v0", {"action_level": "motors"}),
    ):
        noise = 0.05 if kw.get("action_level") == "motors" else 0.2
        w = _pair(env_id, 4, 100, noise, config={"episode_s": 1.0}, **kw)
        print(f"{env_id} {kw}: {w}")
        assert w["obs"] < 1e-4 and w["rew"] < 1e-9, (env_id, w)


@needs_jax
def test_the_per_row_program_matches_too(monkeypatch):
    # Calls whose rows share the step count modulo the tick dividers (always so at 50 Hz
    # control) branch once per substep for the batch; other calls select every tick per row.
    # Forced onto the per-row program, at 50 Hz and at 100 Hz (5 physics steps a period),
    # the results must not change.
    from nanoflie.sim.accel.substeps import JaxSubsteps

    monkeypatch.setattr(JaxSubsteps, "_phase", lambda self: None)
    for seed, hz in ((6, 50.0), (7, 100.0)):
        w = _pair("nanoflie/Hover-v0", seed, 150, 0.9, config={"episode_s": 1.0, "control_hz": hz})
        print(f"per-row program, {hz} Hz: {w}")
        assert w["ends"] >= 3
        assert w["obs"] < 1e-4 and w["rew"] < 1e-9


@needs_jax
def test_nan_and_inf_actions_as_on_the_cpu():
    vecs = [
        gymnasium.make_vec(
            "nanoflie/Hover-v0",
            num_envs=N,
            vectorization_mode="vector_entry_point",
            physics=p,
            config={"episode_s": 1.0},
        )  # fmt: skip
        for p in ("freeflight", "jax")
    ]
    for v in vecs:
        v.reset(seed=1)
    hover = vecs[0].unwrapped.hover_action
    for k in range(40):
        a = hover.astype(np.float32)
        a[1] = np.nan if k < 10 else a[1]
        a[2] = np.inf if 15 <= k < 18 else a[2]
        (o0, r0, t0, *_), (o1, r1, t1, *_) = (v.step(a) for v in vecs)
        assert np.isfinite(o1).all() and np.array_equal(t0, t1), k
        assert np.abs(o0 - o1).max() < 1e-4 and np.abs(r0 - r1).max() < 1e-9, k
    for v in vecs:
        v.close()


def test_jax_without_jax_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(accel, "available", lambda: False)
    with pytest.raises(ImportError, match=r"nanoflie\[accel\]"):
        gymnasium.make_vec(
            "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
            physics="jax",
        )  # fmt: skip


def test_unknown_physics_is_refused():
    with pytest.raises(ValueError, match="physics must be"):
        gymnasium.make_vec(
            "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
            physics="warp",
        )  # fmt: skip


@needs_jax
def test_phase_is_shared_only_when_every_running_row_agrees():
    from types import SimpleNamespace

    from nanoflie.sim import airframe_kernels as vk
    from nanoflie.sim.accel.substeps import JaxSubsteps

    iopt = np.zeros(vk.I_SIZE, dtype=np.int64)
    iopt[[vk.I_RATE_DIV, vk.I_FUS_DIV, vk.I_ATT_DIV, vk.I_AERO_DIV]] = 1, 2, 2, 5
    b = SimpleNamespace(iopt=iopt, k=np.array([20, 40, 5]), s_from=np.zeros(3, dtype=int))
    js = JaxSubsteps.__new__(JaxSubsteps)
    js.b = b
    b.s_to = np.array([5, 5, 5])
    assert js._phase() is None  # row 2 is 5 steps out of phase
    b.s_to = np.array([5, 5, 0])  # ... but has nothing to run
    assert js._phase() == 0
    b.k = np.array([23, 13, 0])
    assert js._phase() == 3


def _gpu() -> bool:
    if not accel.available():
        return False
    import jax

    return any(d.platform == "gpu" for d in jax.devices())


@pytest.mark.gpu
def test_on_a_gpu_the_program_runs_there():
    if not _gpu():  # asked when the test runs: asking JAX starts its threads
        pytest.skip("no GPU for JAX (the CPU runs the tests above)")
    import jax

    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=64, vectorization_mode="vector_entry_point", physics="jax"
    )
    vec.reset(seed=0)
    vec.step(vec.unwrapped.hover_action)
    js = vec.unwrapped._batch._accel
    assert js._const["opt"].devices() == {jax.devices("gpu")[0]}
    vec.close()


@needs_jax
def test_calls_of_any_length_match():
    # The batch advanced straight by uneven step counts (and a row left out): the program's
    # layout follows each call's longest row, and every row agrees with numba's.
    vecs = [
        gymnasium.make_vec(
            "nanoflie/Hover-v0", num_envs=N, vectorization_mode="vector_entry_point", physics=p
        )
        for p in ("freeflight", "jax")
    ]
    for v in vecs:
        v.reset(seed=8)
        v.step(v.unwrapped.hover_action)
    bs = [v.unwrapped._batch for v in vecs]
    for n in ([7, 7, 7], [3, 10, 10], [12, 4, 0], [30, 1, 5]):
        for b in bs:
            b.advance(np.array(n))
        assert np.array_equal(bs[0].k, bs[1].k), n
        assert np.abs(bs[0].qpos - bs[1].qpos).max() < 1e-12, n
        assert np.abs(bs[0].V - bs[1].V).max() < 1e-9, n
    for v in vecs:
        v.close()
