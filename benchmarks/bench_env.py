"""Env steps per second: ``nanoflie/Hover-v0``, ideal-state observations, setpoint actions.

``bench_env(seconds)`` measures the whole env step (action mapping, radio, physics and firmware
for one control period, observation, reward) at the default 50 Hz control rate, with the hover
action plus small noise so the vehicle stays airborne, and resets whenever an episode ends.
``vehicle_only_steps_per_s`` feeds the same setpoint stream straight into ``SimCrazyflie``
(no env code, no resets), so the difference is what the env itself costs.
With ``profile=True`` it also returns where the time goes (cProfile, by own time).

``num_envs=(1, 64, 1024)`` adds the native vector env (``gymnasium.make_vec(...,
vectorization_mode="vector_entry_point")``) at each batch size: env steps per wall second
(all envs together) and simulated seconds per wall second, with autoreset, the same hover
action plus noise, and the load average at the time.
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import time

import numpy as np


def _run(env, seconds: float, rng: np.random.Generator) -> tuple[int, int, float]:
    env.reset(seed=0)
    hover = env.hover_action
    noise = (0.02 * rng.standard_normal((4096, 4))).astype(np.float32)
    steps = resets = 0
    wall0 = time.perf_counter()
    deadline = wall0 + seconds
    while True:
        for _ in range(100):
            _, _, term, trunc, _ = env.step(hover + noise[steps % 4096])
            steps += 1
            if term or trunc:
                env.reset()
                resets += 1
        if time.perf_counter() >= deadline:
            break
    return steps, resets, time.perf_counter() - wall0


def _run_vehicle_only(env, seconds: float) -> tuple[int, float]:
    """The same setpoint stream straight into SimCrazyflie (no env code): the floor."""
    from nanoflie.envs.actions import setpoint_from_action

    lim = env.options.actions
    dt = env.control_dt
    steps = 0
    wall = 0.0
    seed = 0
    while wall < seconds:  # 100-step chunks from fresh airborne starts (resets not timed)
        env.reset(seed=seed)
        seed += 1
        veh = env.vehicle
        a = env.hover_action.tolist()
        w0 = time.perf_counter()
        for k in range(1, 101):
            veh.send_setpoint(setpoint_from_action(veh.t, a, lim))
            veh.step_until(k * dt)
        wall += time.perf_counter() - w0
        steps += 100
    return steps, wall


def _profile_table(prof: cProfile.Profile, top: int) -> list[dict]:
    st = pstats.Stats(prof, stream=io.StringIO())
    total = sum(v[2] for v in st.stats.values())
    rows = []
    for (file, line, name), (_, ncalls, tottime, cumtime, _) in st.stats.items():
        rows.append(
            {
                "function": f"{file.split('/work/main/')[-1]}:{line}({name})",
                "calls": ncalls,
                "own_s": tottime,
                "own_pct": 100.0 * tottime / total,
                "cum_s": cumtime,
            }
        )
    rows.sort(key=lambda r: -r["own_s"])
    return rows[:top]


def bench_vector_env(
    num_envs: int, seconds: float = 5.0, nthread: int = 0, physics: str = "mujoco"
) -> dict:
    """The vector env at ``num_envs``: steps per second of all envs together.

    ``physics="freeflight"``: the compiled free-flight step while the contact gate has the
    contacts off (MuJoCo near anything the vehicle could touch); ``"jax"``: the same on JAX
    (the GPU where JAX has one), with the device and the first step's compile time recorded.
    """
    import gymnasium

    import nanoflie.envs  # noqa: F401  (registers the envs)

    w0 = time.perf_counter()
    env = gymnasium.make_vec(
        "nanoflie/Hover-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        nthread=nthread,
        physics=physics,
    )
    env.reset(seed=0)
    build_s = time.perf_counter() - w0
    rng = np.random.default_rng(0)
    hover = env.unwrapped.hover_action
    noise = (0.02 * rng.standard_normal((64, num_envs, 4))).astype(np.float32)
    w0 = time.perf_counter()
    env.step(hover)  # the compiled kernels load (JAX: compile) outside the timing
    first_step_s = time.perf_counter() - w0
    calls = 0
    wall0 = time.perf_counter()
    while True:
        env.step(hover + noise[calls % 64])
        calls += 1
        if time.perf_counter() - wall0 >= seconds and calls >= 3:
            break
    wall = time.perf_counter() - wall0
    steps = calls * num_envs
    dt = env.unwrapped.control_dt
    out = {
        "num_envs": num_envs,
        "fast_path": env.unwrapped.fast,
        "physics": physics,
        "nthread": nthread,
        "build_and_reset_s": build_s,
        "first_step_s": first_step_s,
        "calls": calls,
        "steps_per_s": steps / wall,
        "sim_s_per_wall_s": steps * dt / wall,
        "us_per_env_step": 1e6 * wall / steps,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    if physics == "jax":
        import jax

        out["jax_device"] = str(jax.devices()[0])
    env.close()
    return out


def vector_physics() -> tuple[str, ...]:
    """The vector env's physics paths this machine can run (``jax`` where JAX is installed)."""
    from nanoflie.sim import accel

    return ("mujoco", "freeflight") + (("jax",) if accel.available() else ())


def bench_env(
    seconds: float = 10.0,
    profile: bool = False,
    top: int = 20,
    num_envs: tuple[int, ...] = (),
    physics: str = "mujoco",
) -> dict:
    """The single env on ``physics`` (and, for ``mujoco``, the same on ``freeflight`` under
    ``"freeflight"``); ``num_envs`` adds the vector env at those batch sizes."""
    from nanoflie.envs.hover import HoverEnv

    env = HoverEnv(action_level="setpoint", observation_source="ideal", physics=physics)
    env.reset(seed=0)  # builds the world outside the timing
    env.step(env.hover_action)  # the compiled kernels load outside the timing
    rng = np.random.default_rng(0)
    steps, resets, wall = _run(env, seconds, rng)
    sim_s = steps * env.control_dt
    out = {
        "env": "nanoflie/Hover-v0",
        "physics": physics,
        "action_level": "setpoint",
        "observation_source": "ideal",
        "control_hz": env.options.control_hz,
        "physics_dt_s": env.options.world.physics_dt,
        "steps": steps,
        "resets": resets,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "realtime_factor": sim_s / wall,
        "us_per_step": 1e6 * wall / steps,
        "target_steps_per_s": 3300,
    }
    v_steps, v_wall = _run_vehicle_only(env, min(seconds, 5.0))
    out["vehicle_only_steps_per_s"] = v_steps / v_wall
    out["env_overhead_us_per_step"] = out["us_per_step"] - 1e6 * v_wall / v_steps
    if profile:
        prof = cProfile.Profile()
        prof.enable()
        _run(env, min(seconds, 5.0), rng)
        prof.disable()
        out["profile_top_own_time"] = _profile_table(prof, top)
    out["load_average"] = [round(x, 2) for x in os.getloadavg()]
    env.close()
    if physics == "mujoco":
        out["freeflight"] = bench_env(seconds, physics="freeflight")
    if num_envs:
        out["vector"] = [
            bench_vector_env(n, min(seconds, 5.0), physics=ph)
            for ph in vector_physics()
            for n in num_envs
        ]
    return out


if __name__ == "__main__":
    import json
    import sys

    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    secs = float(args[0]) if args else 10.0
    sizes = tuple(int(x) for x in args[1].split(",")) if len(args) > 1 else ()
    print(json.dumps(bench_env(secs, profile="--profile" in sys.argv, num_envs=sizes), indent=1))
