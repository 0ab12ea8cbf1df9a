"""``nanoflie bench``: measured figures as JSON. Benchmarks measure; they never assert."""

from __future__ import annotations

import importlib
import importlib.util
import os
import platform
import time
from pathlib import Path

import numpy as np


def _machine() -> dict:
    return {
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def bench_physics(seconds: float = 20.0) -> dict:
    """Physics plus the onboard stack (IMU, Mahony, attitude and rate PID, mixer, motors,
    battery, aero, radio link, telemetry) at firmware rates, no rendering; then the same with
    the host side (mocap and the thesis position controller) in the loop."""
    from nanoflie.flight import fly, spawn_rngs
    from nanoflie.messages import Setpoint
    from nanoflie.scenario import load_scenario
    from nanoflie.sim.crazyflie import SimCrazyflie
    from nanoflie.sim.world import World

    sc = load_scenario("hover_mocap")
    mo = sc.vehicle.motors
    world = World(
        sc.vehicle.model, sc.world, motor_time_constant_s=mo.time_constant_s if mo.lag else None
    )
    vehicle = SimCrazyflie(world, sc.vehicle, spawn_rngs(0))
    thrust = int(sc.controller.thesis_pid.hover_thrust_pwm)
    vehicle.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 0))
    vehicle.step_until(0.5)
    t_sim0 = vehicle.t
    # Wall time, and the best of 1 s chunks (the least disturbed by other load on the machine).
    chunks = []
    w0 = time.perf_counter()
    c0 = time.process_time()
    while vehicle.t < t_sim0 + seconds:
        wc = time.perf_counter()
        t_chunk = vehicle.t
        while vehicle.t < min(t_chunk + 1.0, t_sim0 + seconds) - 1e-9:
            vehicle.send_setpoint(Setpoint(vehicle.t, 0.0, 0.0, 0.0, thrust))
            vehicle.step_until(vehicle.t + 0.01)
            vehicle.telemetry()
        chunks.append((vehicle.t - t_chunk) / (time.perf_counter() - wc))
    wall = time.perf_counter() - w0
    cpu = time.process_time() - c0
    steps = seconds / vehicle.dt
    closed = fly(sc, duration_s=seconds)
    return {
        "physics_dt_s": vehicle.dt,
        "firmware": sc.vehicle.firmware,
        "vehicle_only": {
            "sim_s": seconds,
            "wall_s": wall,
            "steps_per_s": steps / wall,
            "realtime_factor": seconds / wall,
            "us_per_step": wall / steps * 1e6,
            "cpu_s": cpu,
            "realtime_factor_cpu": seconds / cpu,
            "realtime_factor_best_1s": max(chunks),
            "realtime_factor_median_1s": float(np.median(chunks)),
            "load_average_1min": os.getloadavg()[0],
        },
        "closed_loop_mocap": {
            "sim_s": closed.duration_s,
            "wall_s": closed.wall_s,
            "realtime_factor": closed.realtime_factor,
        },
    }


def _optional(module: str, func: str, **kwargs) -> dict:
    """Run ``benchmarks/<file>.py:func`` from the source tree (benchmarks are not installed)."""
    path = Path(__file__).resolve().parents[1] / (module.replace(".", "/") + ".py")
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


def run_benchmarks(which: str = "all", physics_seconds: float = 20.0) -> dict:
    out: dict = {"machine": _machine(), "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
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
        out["env"] = _optional("benchmarks.bench_env", "bench_env")
    return out
