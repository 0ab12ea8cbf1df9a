"""The single vehicle's compiled free-flight path (``world.physics: freeflight``)."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.unit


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
    cfg = {"episode_s": 2.0}
    n, seed = 2, 11
    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=n, vectorization_mode="vector_entry_point",
        physics="freeflight", config=cfg,
    )  # fmt: skip
    singles = [
        gymnasium.make("nanoflie/Hover-v0", config=cfg, physics="freeflight").unwrapped
        for _ in range(n)
    ]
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


def _lossy_hover(physics: str, seconds: float):
    sc = load_scenario("hover_mocap")
    link = dataclasses.replace(sc.vehicle.link, loss=0.3)
    telemetry = dataclasses.replace(sc.vehicle.telemetry, battery_hz=100.0)  # 300 a second
    sc = dataclasses.replace(
        sc,
        world=dataclasses.replace(sc.world, physics=physics),
        vehicle=dataclasses.replace(sc.vehicle, link=link, telemetry=telemetry),
    )
    return fly(sc, duration_s=seconds)


def test_telemetry_pushed_in_the_call_matches_the_radio():
    # A lossy, busier downlink: the call's own delay and loss draws, its lost packets and its
    # block refills (2048 draws) are the delay line's, and the host logs the same telemetry.
    ref, ff = _lossy_hover("mujoco", 8.0), _lossy_hover("freeflight", 8.0)
    la, lb = ref.vehicle.radio.downlink, ff.vehicle.radio.downlink
    assert ff.vehicle.fast.steps_free > 1000
    assert la.sent > 2048 and la.lost > 0.2 * la.sent  # a block boundary, and losses
    assert (lb.sent, lb.lost, lb._i) == (la.sent, la.lost, la._i)
    assert lb._last_arrival == pytest.approx(la._last_arrival, abs=1e-12)
    assert np.asarray(ff.log.vbat) == pytest.approx(np.asarray(ref.log.vbat), abs=1e-9)


def test_renderers_see_mujoco_state_after_world_sync():
    ref, ff = _hover("mujoco", 1.5), _hover("freeflight", 1.5)
    veh, world = ff.vehicle, ff.vehicle.world
    assert veh.fast.resync_due  # the flight ended on a free step: derived data not yet redone
    body = world.vehicle_body
    want = ref.vehicle.world.data.xpos[body].copy()
    assert np.abs(world.data.xpos[body] - want).max() > 1e-4  # stale until someone syncs
    world.sync()  # what the camera and Kinect renderers call before they render
    assert not veh.fast.resync_due
    assert np.abs(world.data.xpos[body] - want).max() < 1e-9


def _long_interval_vehicle(physics: str):
    from nanoflie.envs.airborne import (
        VehicleFactory,
        prime_commander,
        sample_params,
        sample_start,
        spawn_streams,
    )  # fmt: skip
    from nanoflie.envs.options import RandomizationOptions, StartOptions, load_env_options

    o = load_env_options(None, physics)
    rng = np.random.default_rng(5)
    start = sample_start(rng, (0.0, 0.0, 1.0), 0.0, StartOptions())
    params = sample_params(rng, RandomizationOptions(), o)
    veh, hover_pwm = VehicleFactory(o).reset(start, params, spawn_streams(rng))
    prime_commander(veh, hover_pwm)
    return veh


def test_one_long_interval_records_telemetry_in_batches():
    # One 0.6 s interval holds more telemetry than the call records at once: it returns to
    # queue what it has and resumes; the host sees what the MuJoCo path queues.
    ref, ff = _long_interval_vehicle("mujoco"), _long_interval_vehicle("freeflight")
    for veh in (ref, ff):
        veh.step_until(0.6)
    assert ff.fast.steps_free > 200
    qa, qb = list(ref.radio.downlink._q), list(ff.radio.downlink._q)
    assert len(qa) > 100 and len(qa) == len(qb)
    for (ta, ma), (tb, mb) in zip(qa, qb, strict=True):
        assert type(ma) is type(mb) and ta == pytest.approx(tb, abs=1e-12) and ma.t == mb.t
