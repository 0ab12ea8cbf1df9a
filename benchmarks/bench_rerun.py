"""Rerun logging cost: a hover flight without observers, with a no-op observer and with rerun.

``python benchmarks/bench_rerun.py [--seconds S] [--repeats N] [--json FILE]`` flies
``hover_mocap`` for S sim seconds (default 20) N times per variant, interleaved after one
warm-up flight, and prints the figures as JSON: the minimum wall time and the minimum process
CPU time (which counts rerun's own encoder threads and is less disturbed by other load).
With logging off the flight loop runs no observer code at all (an empty observer list), so
"no observer" is the logging-off cost; the no-op observer shows the hooks' own cost.
It measures and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import nanoflie  # noqa: F401  (selects the EGL backend before mujoco loads)
from nanoflie.flight.sim import fly
from nanoflie.pose_sources.context import FlightObserver
from nanoflie.scenario import load_scenario
from nanoflie.viz.rerun_log import rerun_observer


def bench_rerun(seconds: float = 20.0, repeats: int = 5) -> dict:
    sc = load_scenario("hover_mocap")
    walls: dict[str, list[float]] = {"no_observer": [], "noop_observer": [], "rerun_file": []}
    cpus: dict[str, list[float]] = {k: [] for k in walls}
    sizes = []
    fly(sc, seed=0, duration_s=min(seconds, 2.0))  # warm-up: imports, textures, JIT caches
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            for variant in walls:
                if variant == "no_observer":
                    observers = []
                elif variant == "noop_observer":
                    observers = [FlightObserver()]
                else:
                    path = Path(tmp) / f"hover_{i}.rrd"
                    observers = [rerun_observer(sc, 0, path=path)]
                t0, c0 = time.perf_counter(), time.process_time()
                result = fly(sc, seed=0, duration_s=seconds, observers=observers)
                walls[variant].append(time.perf_counter() - t0)
                cpus[variant].append(time.process_time() - c0)
                if variant == "rerun_file":
                    sizes.append(path.stat().st_size)
    best = {k: min(v) for k, v in walls.items()}
    best_cpu = {k: min(v) for k, v in cpus.items()}
    base, base_cpu = best["no_observer"], best_cpu["no_observer"]
    return {
        "scenario": sc.name,
        "sim_seconds": float(result.duration_s),
        "repeats": repeats,
        "wall_s_min": best,
        "wall_s_all": walls,
        "realtime_factor": {k: seconds / v for k, v in best.items()},
        "overhead_pct": {k: 100.0 * (v - base) / base for k, v in best.items()},
        "cpu_s_min": best_cpu,
        "cpu_overhead_pct": {k: 100.0 * (v - base_cpu) / base_cpu for k, v in best_cpu.items()},
        "rerun_cpu_ms_per_sim_s": 1000.0 * (best_cpu["rerun_file"] - base_cpu) / seconds,
        "rrd_bytes": max(sizes),
        "note": "wall times on a shared, loaded 2-core machine; minimum of the repeats",
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    out = json.dumps(bench_rerun(args.seconds, args.repeats), indent=2)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(out + "\n")
    print(out)


if __name__ == "__main__":
    main()
