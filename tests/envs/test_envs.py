"""Contract tests of the gymnasium envs: env checker, determinism, the docstring spec, episode
ends, action-level sign conventions, domain randomisation, rendering and vector envs."""

from __future__ import annotations

import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nanoflie.envs
from nanoflie.envs.hover import HoverEnv
from nanoflie.envs.observations import OBS_FIELDS, obs_slice
from nanoflie.envs.trajectory import TrajectoryEnv
from nanoflie.envs.waypoints import WaypointsEnv

pytestmark = pytest.mark.system

IDS = ("nanoflie/Hover-v0", "nanoflie/Waypoints-v0", "nanoflie/Trajectory-v0")
CLASSES = (HoverEnv, WaypointsEnv, TrajectoryEnv)
LEVELS = ("setpoint", "rates", "motors")
GYRO = obs_slice("gyro_B")


def _rollout(env: gym.Env, seed: int, n: int, action_seed: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    hover = env.unwrapped.hover_action
    out, rewards = [obs], []
    for _ in range(n):
        a = np.clip(hover + 0.1 * rng.standard_normal(4), -1, 1).astype(np.float32)
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


def test_register_is_idempotent_and_ids_exist():
    nanoflie.envs.register_envs()
    nanoflie.envs.register_envs()
    for env_id in IDS:
        assert env_id in gym.registry
    assert gym.spec("nanoflie/Hover-v0").entry_point == "nanoflie.envs.hover:HoverEnv"


def test_import_does_not_load_mujoco():
    code = "import sys, nanoflie.envs; print('mujoco' in sys.modules, 'nanoflie/Hover-v0' in " \
           "__import__('gymnasium').registry)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("level", LEVELS)
def test_env_checker(env_id, level):
    env = gym.make(env_id, action_level=level).unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_env_checker_mocap_source():
    env = HoverEnv(observation_source="mocap", action_level="rates")
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("source", ["ideal", "mocap"])
def test_same_seed_same_rollout(source):
    a = HoverEnv(observation_source=source)
    b = HoverEnv(observation_source=source)
    obs_a, r_a = _rollout(a, seed=7, n=40, action_seed=1)
    obs_b, r_b = _rollout(b, seed=7, n=40, action_seed=1)
    assert obs_a.shape == (41, 26)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(r_a, r_b)
    # the same env reset again with the seed replays the episode; another seed does not
    obs_c, _ = _rollout(a, seed=7, n=40, action_seed=1)
    np.testing.assert_array_equal(obs_a, obs_c)
    obs_d, _ = _rollout(a, seed=8, n=40, action_seed=1)
    assert not np.array_equal(obs_a[0], obs_d[0])


def _table(doc: str, section: str) -> list[list[str]]:
    body = re.split(r"\n\s*## ", doc.split(f"## {section}", 1)[1], maxsplit=1)[0]
    rows = []
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.strip().startswith("|") and cells[0].isdigit():
            rows.append(cells)
    return rows


@pytest.mark.parametrize("cls", CLASSES)
def test_docstring_tables_match_spaces(cls):
    env = cls()
    doc = cls.__doc__
    for section in ("Description", "Action Space", "Observation Space", "Rewards",
                    "Starting State", "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc, section
    obs_rows = _table(doc, "Observation Space")
    space = env.observation_space
    assert f"shape ``{space.shape}``" in doc
    assert len(obs_rows) == space.shape[0]
    names = [f.name for f in OBS_FIELDS for _ in range(f.size)]
    for i, row in enumerate(obs_rows):
        assert int(row[0]) == i
        assert row[1].split("[")[0] == names[i], row
        assert float(row[-2]) == pytest.approx(space.low[i], abs=1e-3), row
        assert float(row[-1]) == pytest.approx(space.high[i], abs=1e-3), row
    act_rows = _table(doc, "Action Space")
    assert len(act_rows) == env.action_space.shape[0]
    for i, row in enumerate(act_rows):
        assert int(row[0]) == i
        space_bounds = (env.action_space.low[i], env.action_space.high[i])
        assert (float(row[-2]), float(row[-1])) == space_bounds
    assert re.search(r"control_hz.*50 Hz", doc.replace("\n", " "))


def test_terminated_on_forced_crash_motors_off():
    env = HoverEnv(action_level="motors")
    env.reset(seed=0)
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.full(4, -1.0, dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc
    assert "floor" in info["crash"] or "contact" in info["crash"]
    assert r < -5.0  # the crash penalty
    # free fall from about 1 m: sqrt(2 h / g) ~ 0.45 s, plus the motor spin-down
    assert 0.3 < info["t"] < 1.2, info["t"]


def test_terminated_on_tilt():
    env = HoverEnv(action_level="rates", config={"crash": {"max_tilt_deg": 30.0}})
    env.reset(seed=0)
    hover = env.hover_action
    for _ in range(100):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0, hover[3]], dtype=np.float32))
        if term or trunc:
            break
    assert term and "tilted" in info["crash"]


def test_truncated_at_time_limit():
    env = HoverEnv(config={"episode_s": 0.2, "control_hz": 50.0})
    env.reset(seed=3)
    flags = [env.step(env.hover_action)[2:4] for _ in range(10)]
    assert flags[:-1] == [(False, False)] * 9
    assert flags[-1] == (False, True)
    assert env.vehicle.t == pytest.approx(0.2)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rates_level_tracks_body_rates(axis):
    """+a on axis i of the rates level turns the body about +x, +y, +z (FLU) at the commanded
    rate: 0.3 of 200 deg/s for roll and pitch, 0.3 of 90 deg/s for yaw. The cross-axis rates
    (motor imbalance, gusts) vary from episode to episode: they are averaged over four."""
    env = HoverEnv(action_level="rates")
    cmd = np.radians(0.3 * (90.0 if axis == 2 else 200.0))
    steps = 15 if axis == 2 else 6  # yaw authority is low: it takes ~0.2 s to spin up
    others = [i for i in range(3) if i != axis]
    cross = []
    for seed in range(4):
        env.reset(seed=seed)
        a = env.hover_action.copy()
        a[axis] = 0.3
        gyro = [env.step(a)[0][GYRO] for _ in range(steps)]
        mean = np.mean(gyro[-3:], axis=0)
        assert mean[axis] == pytest.approx(cmd, rel=0.35), (seed, mean)
        cross.append(np.abs(mean[others]))
    assert np.all(np.mean(cross, axis=0) < 0.3 * cmd), cross


def test_setpoint_level_yawrate_is_clockwise():
    env = HoverEnv()
    env.reset(seed=1)
    a = env.hover_action.copy()
    a[2] = 0.5
    gyro = [env.step(a)[0][GYRO] for _ in range(20)]
    assert np.mean(gyro[-5:], axis=0)[2] == pytest.approx(-np.radians(45.0), rel=0.35)


def test_setpoint_level_roll_moves_minus_y():
    """cflib convention: +roll is right side down, so the vehicle drifts towards -y."""
    env = HoverEnv()
    obs0, _ = env.reset(seed=2)
    a = env.hover_action.copy()
    a[0] = 0.5
    for _ in range(25):
        obs, *_ = env.step(a)
    assert obs[obs_slice("attitude_rpy_onboard")][0] > 0.1
    assert obs[1] - obs0[1] < -0.05


def test_domain_randomisation_from_reset_options():
    env = HoverEnv(observation_source="mocap")
    rand = {"mass_scale": [0.8, 1.2], "battery_soc": [0.3, 0.9], "mocap_lag_s": [0.01, 0.05]}
    draws = []
    for seed in range(6):
        env.reset(seed=seed, options={"randomization": rand})
        p = env.params
        assert 0.8 <= p.mass_scale <= 1.2 and 0.3 <= p.battery_soc <= 0.9
        assert env.vehicle.battery.soc == pytest.approx(p.battery_soc)
        assert env._pose.source.opts.lag_s == pytest.approx(p.mocap_lag_s)
        draws.append(p.mass_scale)
    assert len(set(draws)) == 6
    # a heavier vehicle needs more hover thrust
    env.reset(seed=0, options={"randomization": {"mass_scale": [1.0, 1.0]}})
    light, m1 = env.hover_action[3], env.vehicle.mass
    env.reset(seed=0, options={"randomization": {"mass_scale": [1.3, 1.3]}})
    assert env.vehicle.mass == pytest.approx(1.3 * m1)
    assert env.hover_action[3] > light
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"mass": 2})


def test_hover_action_holds_altitude_briefly():
    """The primed hover: open loop, the vehicle stays within a few cm for 0.5 s."""
    env = HoverEnv(config={"vehicle": {"motors": {"imbalance": False}}})
    obs0, _ = env.reset(seed=4, options={"start": {"max_speed_m_s": 0.0, "max_rate_deg_s": 0.0,
                                                   "max_tilt_deg": 0.0}})
    for _ in range(25):
        obs, *_ = env.step(env.hover_action)
    assert abs(obs[2] - obs0[2]) < 0.05


def test_waypoints_advance_and_trajectory_moves():
    env = WaypointsEnv(config={"waypoints": {"reach_radius_m": 5.0, "dwell_s": 0.1}})
    env.reset(seed=0)
    infos = [env.step(env.hover_action)[4] for _ in range(12)]
    reached = [i["waypoints_reached"] for i in infos]
    assert reached[3] == 0 and reached[4] == 1 and reached[-1] == 2  # every 0.1 s = 5 steps
    assert infos[-1]["waypoint_index"] == 2
    assert env.goal.p_BinW == (1.0, 1.0, 1.0)  # the third default waypoint
    traj = TrajectoryEnv()
    obs, _ = traj.reset(seed=0)
    g = obs_slice("goal_p_BinW")
    obs2, *_ = traj.step(traj.hover_action)
    # figure eight: goal x speed at t=0 is ax * 2 pi / T = 0.628 m/s
    assert (obs2[g][0] - obs[g][0]) / 0.02 == pytest.approx(2 * np.pi / 10.0, rel=0.01)


@pytest.mark.parametrize("camera", ["chase", "cf/pal"])
def test_render_rgb_array(camera):
    env = HoverEnv(render_mode="rgb_array", render_camera=camera,
                   config={"render_width": 64, "render_height": 48})
    env.reset(seed=0)
    img = env.render()
    env.close()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 1.0  # not a blank frame


def test_bad_arguments_name_the_allowed_values():
    with pytest.raises(ValueError, match="allowed: setpoint, rates, motors"):
        HoverEnv(action_level="torques")
    with pytest.raises(ValueError, match="allowed: ideal, mocap"):
        HoverEnv(observation_source="vislam")


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs(vector_cls):
    fns = [lambda: gym.make("nanoflie/Hover-v0") for _ in range(2)]
    kwargs = {"context": "fork"} if vector_cls is gym.vector.AsyncVectorEnv else {}
    venv = vector_cls(fns, **kwargs)
    try:
        obs, _ = venv.reset(seed=[0, 1])
        assert obs.shape == (2, 26)
        assert not np.array_equal(obs[0], obs[1])
        for _ in range(3):
            obs, rew, term, trunc, info = venv.step(np.zeros((2, 4), dtype=np.float32))
        assert obs.shape == (2, 26) and rew.shape == (2,)
        assert np.all(np.isfinite(obs)) and np.all(info["t"] == pytest.approx(0.06))
    finally:
        venv.close()


def test_import_nanoflie_registers_the_envs():
    """A fresh interpreter: ``import nanoflie`` alone makes ``gymnasium.make`` find the ids."""
    import subprocess
    import sys

    code = (
        "import nanoflie, gymnasium\n"
        "ids = [i for i in gymnasium.registry if i.startswith('nanoflie/')]\n"
        "print(sorted(ids))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "nanoflie/Hover-v0" in out.stdout
    assert "nanoflie/Waypoints-v0" in out.stdout
    assert "nanoflie/Trajectory-v0" in out.stdout


# -- one physics knob; unknown and inapplicable keywords are errors ----------------------------
def test_the_physics_keyword_sets_the_single_and_the_vector_env():
    single = gym.make("nanoflie/Hover-v0", physics="freeflight").unwrapped
    assert single.options.world.physics == "freeflight"
    vec = gym.make_vec(
        "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
        physics="freeflight",
    )  # fmt: skip
    assert vec.unwrapped.physics == "freeflight"  # the batch's path; its rows reset on MuJoCo
    per_env = gym.make_vec(
        "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
        physics="freeflight", config={"vehicle": {"firmware": "cf2"}},
    )  # fmt: skip
    assert per_env.unwrapped.slow_reason is not None
    assert all(e.options.world.physics == "freeflight" for e in per_env.unwrapped.envs)
    with pytest.raises(ValueError, match="disagrees"):
        gym.make(
            "nanoflie/Hover-v0", physics="mujoco", config={"world": {"physics": "freeflight"}}
        )


def test_a_misspelt_keyword_is_an_error_not_a_default():
    with pytest.raises(TypeError, match="physic"):
        gym.make("nanoflie/Hover-v0", physic="freeflight")
    with pytest.raises(TypeError, match="observation_sorce"):
        gym.make_vec(
            "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
            observation_sorce="mocap",
        )  # fmt: skip


def test_world_options_that_do_not_apply_to_an_env_are_refused():
    from nanoflie.core.errors import ScenarioError

    with pytest.raises(ScenarioError, match="start_p does not apply"):
        gym.make("nanoflie/Hover-v0", config={"world": {"start_p": [1.0, 0.0, 0.0]}})
    with pytest.raises(ScenarioError, match="does not divide the 500 Hz rate loop"):
        gym.make("nanoflie/Hover-v0", config={"world": {"physics_dt": 0.0015}})


def test_jax_physics_on_the_per_env_path_is_an_error():
    pytest.importorskip("jax")
    with pytest.raises(ValueError, match="needs the batched path"):
        gym.make_vec(
            "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
            physics="jax", config={"vehicle": {"firmware": "cf2"}},
        )  # fmt: skip
