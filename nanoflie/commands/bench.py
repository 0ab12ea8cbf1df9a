"""``nanoflie bench``: measured figures as JSON. Benchmarks measure; they never assert."""

from __future__ import annotations

import importlib
import importlib.util
import os
import platform
import time
from pathlib import Path

import numpy as np


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _machine() -> dict:
    import mujoco

    return {
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "system": platform.system(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
    }


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (os.getloadavg), to read a figure against."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return []


def bare_mj_step(
    model, state: np.ndarray, contacts: bool, steps: int = 20000, burst: int = 500
) -> dict:
    """``mujoco.mj_step`` alone on ``model`` from ``state`` (mjSTATE_INTEGRATION), controls held.

    The state is restored every ``burst`` steps (not timed), so that the body stays near
    where the flight had it; ``contacts`` switches MuJoCo's contact detection on or off.
    """
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    flags = model.opt.disableflags
    model.opt.disableflags = (flags & ~bit) if contacts else (flags | bit)
    d = mujoco.MjData(model)
    wall = 0.0
    done = 0
    try:
        while done < steps:
            mujoco.mj_setState(model, d, state, spec)
            mujoco.mj_forward(model, d)
            w0 = time.perf_counter()
            for _ in range(burst):
                mujoco.mj_step(model, d)
            wall += time.perf_counter() - w0
            done += burst
    finally:
        model.opt.disableflags = flags
    dt = float(model.opt.timestep)
    return {"us_per_step": 1e6 * wall / done, "realtime_factor": done * dt / wall}


def _timed_flight(fly, sc, seconds: float) -> dict:
    """One hover flight of ``seconds``: its wall and CPU times (and the flight, as ``result``)."""
    c0 = time.process_time()
    r = fly(sc, duration_s=seconds)
    cpu = time.process_time() - c0
    v = r.vehicle
    return {
        "sim_s": r.duration_s,
        "steps": int(round(r.duration_s / v.dt)),
        "step_wall_s": v.step_wall_s,
        "loop_wall_s": r.wall_s,
        "cpu_s": cpu,
        "stable": r.stable,
        "result": r,
    }


def _ratios(bare: dict, us: float) -> dict:
    """Bare ``mj_step``'s time per step over a path's: 1 is MuJoCo's own speed."""
    return {
        "contacts_on": bare["contacts_on"]["us_per_step"] / us,
        "contacts_off": bare["contacts_off"]["us_per_step"] / us,
    }


def _freeflight_figures(runs: list[dict], last, bare: dict) -> dict:
    best = min(runs, key=lambda x: x["step_wall_s"])
    us = best["step_wall_s"] / best["steps"] * 1e6
    v = last.vehicle
    return {
        "us_per_step": us,
        "realtime_factor": best["sim_s"] / best["step_wall_s"],
        "ratio_to_bare_mj_step": _ratios(bare, us),
        "free_step_fraction": v.fast.steps_free / max(1, round(last.duration_s / v.dt)),
        "stable": all(x["stable"] for x in runs),
        "realtime_factor_all_repeats": [x["sim_s"] / x["step_wall_s"] for x in runs],
    }


def _env_hover(bare: dict, physics: str, seconds: float) -> dict:
    """The single ``Hover-v0`` env near its hover action on ``physics``: time in step_until."""
    import gymnasium

    import nanoflie.envs  # noqa: F401  (registers the envs)

    env = gymnasium.make("nanoflie/Hover-v0", physics=physics).unwrapped
    rng = np.random.default_rng(0)
    best = None
    for _ in range(2):
        env.reset(seed=0)
        veh, w0, s0 = env.vehicle, env.vehicle.step_wall_s, env.vehicle._step
        for _ in range(int(seconds * env.options.control_hz)):
            a = env.hover_action + 0.02 * rng.standard_normal(4)
            if any(env.step(a.astype(np.float32))[2:4]):
                break
        us = 1e6 * (veh.step_wall_s - w0) / max(1, veh._step - s0)
        best = us if best is None else min(best, us)
    env.close()
    return {"us_per_step": best, "ratio_to_bare_mj_step": _ratios(bare, best)}


def bench_physics(seconds: float = 20.0, repeats: int = 3) -> dict:
    """Physics plus the onboard stack (IMU, Mahony, attitude and rate PID, mixer, motors,
    battery, aero, radio link, telemetry) at firmware rates, no rendering, during a real
    closed-loop hover on motion capture; and the whole loop with the host side (mocap, the
    thesis position controller, logging) included.

    ``physics_firmware`` is the simulated time over the wall time spent inside the vehicle's
    ``step_until`` (physics and firmware only). Each figure is the best of ``repeats`` flights,
    the one least disturbed by other load; the load average is reported beside it. A 1 s
    flight first loads the compiled firmware kernels (``nanoflie.core.jit``; compiled on the very
    first run, then cached on disk), so that no timed flight pays for it.

    ``freeflight`` is the same hover on ``world.physics: freeflight`` (the compiled path of
    :mod:`nanoflie.sim.fast_step`), its flights interleaved with the default path's, and both
    paths' ratios to bare ``mj_step`` on the same world, measured in the same run.
    """
    import dataclasses

    from nanoflie.core.jit import ENABLED
    from nanoflie.flight.sim import fly
    from nanoflie.scenario import load_scenario

    sc = load_scenario("hover_mocap")
    sc_ff = dataclasses.replace(sc, world=dataclasses.replace(sc.world, physics="freeflight"))
    w0 = time.perf_counter()
    fly(sc, duration_s=1.0)
    warmup_s = time.perf_counter() - w0
    fly(sc_ff, duration_s=1.0)
    runs, runs_ff = [], []
    for _ in range(max(1, repeats)):
        runs.append(_timed_flight(fly, sc, seconds))
        runs_ff.append(_timed_flight(fly, sc_ff, seconds))
    r = runs[-1].pop("result")
    r_ff = runs_ff[-1].pop("result")
    for run in runs + runs_ff:
        run.pop("result", None)
    best = min(runs, key=lambda x: x["step_wall_s"])
    best_loop = min(runs, key=lambda x: x["loop_wall_s"])
    bare = _bare_figures(r.vehicle)
    us = best["step_wall_s"] / best["steps"] * 1e6
    return {
        "physics_dt_s": sc.world.physics_dt,
        "firmware": sc.vehicle.firmware,
        "compiled_firmware": ENABLED,
        "warmup_wall_s": warmup_s,
        "scenario": sc.name,
        "load_average": load_average(),
        "bare_mj_step": bare,
        "ratio_to_bare_mj_step": _ratios(bare, us),
        "physics_firmware": {
            "sim_s": best["sim_s"],
            "wall_s": best["step_wall_s"],
            "realtime_factor": best["sim_s"] / best["step_wall_s"],
            "us_per_step": us,
            "realtime_factor_all_repeats": [x["sim_s"] / x["step_wall_s"] for x in runs],
        },
        "freeflight": _freeflight_figures(runs_ff, r_ff, bare),
        "env_hover_50hz": {
            "note": "Hover-v0 at 50 Hz control (10 physics steps per host interval)",
            "mujoco": _env_hover(bare, "mujoco", seconds),
            "freeflight": _env_hover(bare, "freeflight", seconds),
        },
        "closed_loop_mocap": {
            "sim_s": best_loop["sim_s"],
            "wall_s": best_loop["loop_wall_s"],
            "realtime_factor": best_loop["sim_s"] / best_loop["loop_wall_s"],
            "cpu_s": best_loop["cpu_s"],
            "stable": all(x["stable"] for x in runs),
        },
    }


def _bare_figures(vehicle) -> dict:
    """Bare ``mj_step`` on the flight's own world and state, contacts on and off (best of 3)."""
    import mujoco

    m, d = vehicle.model, vehicle.data
    state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    out = {}
    for name, on in (("contacts_on", True), ("contacts_off", False)):
        runs = [bare_mj_step(m, state, on) for _ in range(3)]
        out[name] = min(runs, key=lambda x: x["us_per_step"])
    return out


def _optional(module: str, func: str, **kwargs) -> dict:
    """Run ``benchmarks/<file>.py:func`` from the source tree (benchmarks are not installed)."""
    path = Path(__file__).resolve().parents[2] / (module.replace(".", "/") + ".py")
    try:
        if not path.exists():
            raise ImportError(f"{path} not found (benchmarks run from a source checkout)")
        spec = importlib.util.spec_from_file_location(module.replace(".", "_"), path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    except ImportError as exc:
        return {"available": False, "reason": str(exc)}
    fn = getattr(mod, func, None)
    if fn is None:
        return {"available": False, "reason": f"{module}.{func} missing"}
    return fn(**kwargs)


def run_benchmarks(
    which: str = "all", physics_seconds: float = 20.0, num_envs: tuple[int, ...] = ()
) -> dict:
    """The figures of ``which``; ``num_envs`` adds the vector env at those batch sizes."""
    out: dict = {
        "machine": _machine(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "load_average_start": load_average(),
    }
    np.random.default_rng(0)
    if which in ("physics", "all"):
        out["physics"] = bench_physics(physics_seconds)
    if which in ("camera", "all"):
        out["camera"] = _optional("benchmarks.bench_camera", "bench_camera")
    if which in ("kinect", "all"):
        out["kinect"] = _optional("benchmarks.bench_kinect", "bench_kinect")
    if which in ("vislam", "all"):
        out["vislam"] = _optional("benchmarks.bench_vislam", "bench_vislam")
    if which in ("env", "all"):
        out["env"] = _optional("benchmarks.bench_env", "bench_env", num_envs=tuple(num_envs))
    out["load_average_end"] = load_average()
    return out
