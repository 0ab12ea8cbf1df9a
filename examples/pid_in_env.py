"""The project's thesis position controller flown through the gymnasium API.

Runs ``nanoflie/Hover-v0`` with mocap observations and the ``hover_mocap`` scenario's vehicle,
mocap and controller options, drives it with :class:`ThesisPositionController` (its setpoints
mapped to the normalised ``setpoint`` action), and compares the hover RMSE over the last
``--hover-s`` seconds with ``nanoflie fly hover_mocap`` (the flight loop, same seed).

    .venv/bin/python examples/pid_in_env.py [--seed 0] [--hover-s 60] [--settle-s 10]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.analysis.metrics import hover_metrics
from nanoflie.control.position import ThesisPositionController
from nanoflie.core.messages import Goal, PoseEstimate
from nanoflie.envs.actions import unit_from_thrust
from nanoflie.envs.observations import obs_slice
from nanoflie.envs.options import EnvOptions, HoverOptions
from nanoflie.scenario import Scenario, load_scenario

P, Q = obs_slice("p_BinW"), obs_slice("q_WtoB_wxyz")
GOAL_P, GOAL_YAW = obs_slice("goal_p_BinW"), obs_slice("goal_yaw")


def env_options(sc: Scenario, settle_s: float, hover_s: float) -> EnvOptions:
    """The scenario's vehicle, room, mocap and setpoint rate as env options."""
    goal = sc.mission.segments[0].goal
    return EnvOptions(
        control_hz=sc.controller.setpoint_hz,
        episode_s=settle_s + hover_s,
        room=sc.world.room,
        physics_dt=sc.world.physics_dt,
        vehicle=sc.vehicle,
        mocap=sc.pose_source.mocap,
        hover=HoverOptions(goal=tuple(goal)),
    )


def fly_env(sc: Scenario, seed: int, settle_s: float, hover_s: float) -> dict:
    env = gym.make("nanoflie/Hover-v0", action_level="setpoint", observation_source="mocap",
                   config=env_options(sc, settle_s, hover_s))
    lim = env.unwrapped.options.actions
    ctl = ThesisPositionController(sc.controller.thesis_pid)
    obs, info = env.reset(seed=seed)
    t_log, p_log, ref_log = [], [], []
    wall0 = time.perf_counter()
    steps = 0
    while True:
        pose = PoseEstimate(info["t"], obs[P].astype(float), obs[Q].astype(float), "mocap")
        goal = Goal(obs[GOAL_P].astype(float), float(obs[GOAL_YAW][0]))
        sp = ctl.update(pose, goal)
        action = np.array([sp.roll_deg / lim.max_roll_deg, sp.pitch_deg / lim.max_pitch_deg,
                           sp.yawrate_deg_s / lim.max_yawrate_deg_s,
                           unit_from_thrust(sp.thrust, lim)], dtype=np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        t_log.append(info["t"])
        p_log.append(info["p_BinW"])
        ref_log.append(goal.p_BinW)
        if terminated or truncated:
            break
    wall = time.perf_counter() - wall0
    env.close()
    t = np.asarray(t_log)
    window = t > settle_s
    m = hover_metrics(np.asarray(ref_log)[window], np.asarray(p_log)[window])
    return {"metrics": m, "terminated": bool(terminated), "crash": info["crash"],
            "steps": steps, "wall_s": wall, "steps_per_s": steps / wall}


def fly_reference(sc: Scenario, seed: int) -> dict:
    from nanoflie.flight.sim import fly

    result = fly(sc, seed=seed)
    a = result.log.arrays()
    hover = a["record"] == "hover"
    return {"metrics": hover_metrics(a["p_ref"][hover], a["p_gt"][hover]),
            "stable": result.stable, "wall_s": result.wall_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--hover-s", type=float, default=60.0)
    ap.add_argument("--settle-s", type=float, default=10.0)
    ap.add_argument("--scenario", default="hover_mocap")
    ap.add_argument("--margin", type=float, default=0.3,
                    help="allowed relative difference of the mean 3-D RMSE (exit 1 beyond)")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    rows: dict[str, list[float]] = {"fly": [], "env": []}
    print(f"{'seed':>4s} {'run':28s} {'x':>6s} {'y':>6s} {'z':>6s} {'xyz':>6s}  hover RMSE, cm")
    for seed in args.seeds:
        ref = fly_reference(sc, seed)
        env = fly_env(sc, seed, args.settle_s, args.hover_s)
        for key, name, r in (("fly", f"nanoflie fly {args.scenario}", ref),
                             ("env", "Hover-v0 + thesis PID", env)):
            rm = r["metrics"]["rmse_cm"]
            rows[key].append(rm["xyz"])
            cells = " ".join(f"{rm[k]:6.2f}" for k in ("x", "y", "z", "xyz"))
            print(f"{seed:4d} {name:28s} {cells}")
        print(f"     env: {env['steps']} steps in {env['wall_s']:.1f} s "
              f"({env['steps_per_s']:.0f} steps/s), crash: {env['crash'] or 'none'}")
    fly_mean, env_mean = float(np.mean(rows["fly"])), float(np.mean(rows["env"]))
    rel = abs(env_mean - fly_mean) / fly_mean
    ok = rel <= args.margin
    print(f"mean 3-D hover RMSE: fly {fly_mean:.2f} cm, env {env_mean:.2f} cm, "
          f"difference {100 * rel:.0f} % ({'within' if ok else 'OUTSIDE'} the "
          f"{100 * args.margin:.0f} % margin)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
