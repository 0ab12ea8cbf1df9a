"""The single vehicle's compiled free-flight path (``world.physics: freeflight``)."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.flight import fly
from nanoflie.scenario import load_scenario


def _hover(physics: str, seconds: float):
    sc = load_scenario("hover_mocap")
    sc = dataclasses.replace(sc, world=dataclasses.replace(sc.world, physics=physics))
    return fly(sc, duration_s=seconds)


def test_fly_hover_mocap_on_both_paths():
    ref, ff = _hover("mujoco", 3.0), _hover("freeflight", 3.0)
    assert ref.stable and ff.stable
    assert ref.vehicle.fast is None
    steps = int(round(ff.duration_s / ff.vehicle.dt))
    assert ff.vehicle.fast.steps_free > steps // 3  # airborne: the free-flight step flew it
    p_ref, p_ff = np.asarray(ref.log.p_gt), np.asarray(ff.log.p_gt)
    assert p_ref.shape == p_ff.shape
    diff = float(np.abs(p_ff - p_ref).max())
    print(f"hover_mocap: largest position difference free flight vs MuJoCo {diff:.3g} m")
    assert np.abs(p_ref[:, 2]).max() > 0.5  # it took off
    assert diff < 1e-6
    # What the host reads from MuJoCo is as the MuJoCo path leaves it: derived data one
    # step behind the state, the same sensors, the same time.
    a, b = ref.vehicle.data, ff.vehicle.data
    assert np.abs(b.xpos - a.xpos).max() < 1e-6
    assert np.abs(b.sensordata - a.sensordata).max() < 1e-6
    assert np.abs(b.qacc - a.qacc).max() < 1e-4
    assert b.time == pytest.approx(a.time, abs=1e-12)
    va, vb = ref.vehicle, ff.vehicle
    assert va.commander.watchdog_state == vb.commander.watchdog_state
    assert va.battery.vbat == pytest.approx(vb.battery.vbat, abs=1e-9)
    assert va.rotor_thrust == pytest.approx(vb.rotor_thrust, abs=1e-6)
    assert vb.firmware.imu.i == va.firmware.imu.i
    assert len(vb.radio.downlink._q) == len(va.radio.downlink._q)
    # The telemetry the compiled call records is sent as the radio's own tick sends it.
    for (ta, ma), (tb, mb) in zip(va.radio.downlink._q, vb.radio.downlink._q, strict=True):
        assert type(ma) is type(mb) and ta == pytest.approx(tb, abs=1e-12)
        for fa, fb in zip(dataclasses.astuple(ma), dataclasses.astuple(mb), strict=True):
            assert np.asarray(fb) == pytest.approx(np.asarray(fa), abs=1e-6)
    assert va.radio.schedule.tolist() == vb.radio.schedule.tolist()
    assert len(ref.log.vbat) > 100  # the host's view of the battery telemetry
    assert np.asarray(ff.log.vbat) == pytest.approx(np.asarray(ref.log.vbat), abs=1e-9)


def test_physics_option_is_validated():
    sc = load_scenario("hover_mocap", ["world.physics=freeflight"])
    assert sc.world.physics == "freeflight"
    assert load_scenario("hover_mocap").world.physics == "mujoco"
    with pytest.raises(Exception, match="physics"):
        load_scenario("hover_mocap", ["world.physics=bullet"])


def test_vector_env_freeflight_rows_equal_the_single_env():
    # The same kernels in the same order: the vector env's free-flight rows and the single
    # env on world.physics freeflight agree bit for bit (vehicles airborne from the reset).
    cfg = {"episode_s": 2.0, "physics": "freeflight"}
    n, seed = 2, 11
    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point",
        physics="freeflight", config=cfg,
    )  # fmt: skip
    singles = [gymnasium.make("nanoflie/Hover-v0", config=cfg).unwrapped for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    ref = np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(obs, ref)
    rng = np.random.default_rng(seed)
    hover = vec.unwrapped.hover_action
    for k in range(60):
        a = (hover + 0.05 * rng.standard_normal((n, 4))).astype(np.float32)
        obs, rew, term, trunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            o, r, t, tr, _ = e.step(a[i])
            assert np.array_equal(obs[i], o), (k, i, np.abs(obs[i] - o).max())
            assert rew[i] == r and term[i] == t and trunc[i] == tr
    assert all(e.vehicle.fast.steps_free > 0 for e in singles)
    vec.close()
