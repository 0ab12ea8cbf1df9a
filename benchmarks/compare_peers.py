"""Throughput side by side: nanoflie's envs against crazyflow and gym-pybullet-drones.

Measured in one run on one machine, with the load average beside each figure:

- nanoflie ``Hover-v0``: the single env (50 Hz control, on both physics paths) and the native
  vector env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) at each
  batch size,
  with MuJoCo stepping every vehicle (``physics="mujoco"``) and with the compiled free-flight
  step while the contact gate has the contacts off (``physics="freeflight"``), and where JAX
  is installed in this venv (``nanoflie[accel]``) the same on JAX (``physics="jax"``, on the
  GPU where JAX has one);
- crazyflow (PyPI) ``ReachPosEnv``, JAX on the CPU, 500 Hz env steps, at the same batch sizes;
- gym-pybullet-drones ``HoverAviary`` (kinematic observations, RPM actions, 30 Hz control).

Every figure is env steps per wall second (all envs of a batch together) and simulated
seconds per wall second. The peers are never a dependency of nanoflie or of its tests: they
live in a side virtual environment outside the checkout, which this script calls as a
subprocess (``--peers-python``, or the ``NANOFLIE_PEERS_PYTHON`` variable)::

    python3 -m venv ~/peers-venv                   # anywhere outside the repository
    ~/peers-venv/bin/pip install crazyflow         # pulls JAX (CPU) and MuJoCo
    # gym-pybullet-drones is not on PyPI: clone the utiasDSL/gym-pybullet-drones repository
    # and install the clone (it pulls pybullet):
    ~/peers-venv/bin/pip install -e ./gym-pybullet-drones

    .venv/bin/python benchmarks/compare_peers.py --peers-python ~/peers-venv/bin/python \\
        --num-envs 1,64,1024 --json runs/compare_peers.json

A peer that is not installed in the side venv is reported as unavailable, with the reason.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# -- the peers (run inside the side venv) -----------------------------------------------------
def peer_crazyflow(num_envs: int, seconds: float) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from crazyflow.envs import ReachPosEnv

    env = ReachPosEnv(num_envs=num_envs, device="cpu")
    env.reset(seed=0)
    action = jnp.asarray(np.zeros(env.action_space.shape, dtype=np.float32))
    for _ in range(3):  # compile outside the timing
        jax.block_until_ready(env.step(action)[0])
    calls = 0
    w0 = time.perf_counter()
    while time.perf_counter() - w0 < seconds or calls < 3:
        obs = env.step(action)[0]
        calls += 1
    jax.block_until_ready(obs)
    wall = time.perf_counter() - w0
    steps = calls * num_envs
    return {
        "peer": "crazyflow",
        "env": "ReachPosEnv",
        "num_envs": num_envs,
        "control_hz": env.freq,
        "steps_per_s": steps / wall,
        "sim_s_per_wall_s": steps / env.freq / wall,
        "load_average": _load(),
        "version": _version("crazyflow"),
        "jax": jax.__version__,
    }


def peer_gym_pybullet_drones(num_envs: int, seconds: float) -> dict:
    import numpy as np
    from gym_pybullet_drones.envs.HoverAviary import HoverAviary
    from gym_pybullet_drones.utils.enums import ActionType, ObservationType

    env = HoverAviary(obs=ObservationType.KIN, act=ActionType.RPM)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    steps = 0
    w0 = time.perf_counter()
    while time.perf_counter() - w0 < seconds:
        _, _, term, trunc, _ = env.step(action)
        steps += 1
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - w0
    hz = env.CTRL_FREQ
    env.close()
    return {
        "peer": "gym-pybullet-drones",
        "env": "HoverAviary",
        "num_envs": 1,
        "control_hz": hz,
        "steps_per_s": steps / wall,
        "sim_s_per_wall_s": steps / hz / wall,
        "load_average": _load(),
        "version": _version("gym-pybullet-drones"),
    }


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


PEERS = {"crazyflow": peer_crazyflow, "gym-pybullet-drones": peer_gym_pybullet_drones}


def run_peer(python: str | None, peer: str, num_envs: int, seconds: float) -> dict:
    """One peer figure from the side venv, or why there is none."""
    if not python:
        return {
            "peer": peer,
            "num_envs": num_envs,
            "available": False,
            "reason": "no --peers-python (or NANOFLIE_PEERS_PYTHON) given",
        }
    cmd = [python, __file__, "--peer", peer, "--num-envs", str(num_envs), "--seconds", str(seconds)]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    if p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"peer": peer, "num_envs": num_envs, "available": False, "reason": tail[0]}
    return {**json.loads(p.stdout.strip().splitlines()[-1]), "available": True}


# -- nanoflie (this venv) ---------------------------------------------------------------------
def nanoflie_figures(sizes: list[int], seconds: float) -> list[dict]:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_env import bench_env, bench_vector_env, vector_physics

    single = bench_env(seconds)
    out = [
        {
            "peer": "nanoflie",
            "env": f"Hover-v0 (single env, {s['physics']})",
            "num_envs": 1,
            "control_hz": s["control_hz"],
            "steps_per_s": s["steps_per_s"],
            "sim_s_per_wall_s": s["realtime_factor"],
            "load_average": s["load_average"],
        }
        for s in (single, single["freeflight"])
    ]
    for n, physics in [(n, ph) for ph in vector_physics() for n in sizes]:
        v = bench_vector_env(n, seconds, physics=physics)
        where = f", {v['jax_device']}" if "jax_device" in v else ""
        out.append(
            {
                "peer": "nanoflie",
                "env": f"Hover-v0 (vector env, {physics}{where})",
                "num_envs": n,
                "control_hz": single["control_hz"],
                "steps_per_s": v["steps_per_s"],
                "sim_s_per_wall_s": v["sim_s_per_wall_s"],
                "load_average": v["load_average"],
            }
        )
    return out


def table(rows: list[dict]) -> str:
    lines = [
        "| what | envs | control Hz | steps/s | simulated s per wall s | load |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = f"{r['peer']} {r.get('env', '')}".strip()
        if not r.get("available", True):
            lines.append(f"| {name} | {r['num_envs']} | - | unavailable: {r['reason']} | - | - |")
            continue
        lines.append(
            f"| {name} | {r['num_envs']} | {r['control_hz']:g} | "
            f"{r['steps_per_s']:,.0f} | {r['sim_s_per_wall_s']:,.1f} | "
            f"{r['load_average'][0] if r['load_average'] else '-'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--peers-python", default=os.environ.get("NANOFLIE_PEERS_PYTHON"))
    ap.add_argument("--num-envs", default="1,64,1024")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--peer", choices=sorted(PEERS), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.peer:  # inside the side venv: one figure as JSON
        print(json.dumps(PEERS[a.peer](int(a.num_envs), a.seconds)))
        return 0
    sizes = [int(x) for x in a.num_envs.split(",")]
    from nanoflie.commands.bench import _machine

    out = {
        "machine": _machine(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "load_average_start": _load(),
    }
    rows = nanoflie_figures(sizes, a.seconds)
    rows += [run_peer(a.peers_python, "crazyflow", n, a.seconds) for n in sizes]
    rows.append(run_peer(a.peers_python, "gym-pybullet-drones", 1, a.seconds))
    out["rows"] = rows
    out["load_average_end"] = _load()
    out["table"] = table(rows)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    print(out["table"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
