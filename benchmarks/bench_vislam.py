"""Benchmark: the VI-SLAM, ms per 720x576 interlaced PAL frame (budget: median 20, p95 40).

A scripted hand-held sequence (:mod:`nanoflie.sim.vislam_scene`: held, lifted 1 m,
then moved around) is rendered first with all camera artefacts; then the SLAM runs on it and
every frame is timed, wall clock and the tracking thread's CPU time (which the load of other
processes does not inflate). Bundle adjustment runs on its own thread (``mode: thread``); the
figures for keyframe frames show whether insertion ever blocks a frame. It measures; it asserts
nothing. ``python benchmarks/bench_vislam.py`` prints JSON.
"""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import dataclasses
import json
import os
import time

import numpy as np

from nanoflie.estimation.vislam.manager import VisualInertialSlam
from nanoflie.estimation.vislam.options import OptimiserOptions, ScaleOptions, SlamOptions
from nanoflie.sim.vislam_scene import SequenceOptions, render_sequence, run_sequence


def _stats(a) -> dict:
    a = np.asarray(a, float)
    if a.size == 0:
        return {"p50": None, "p95": None, "max": None}
    return {"p50": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}


def bench_vislam(duration_s: float = 10.0, seed: int = 0) -> dict:
    """Render ``duration_s`` of frames, then time the SLAM on them; figures in ms."""
    seq_opts = SequenceOptions(duration_s=duration_s, speed=1.5, attitude_noise_deg=0.2)
    w0 = time.perf_counter()
    seq = render_sequence(seed, seq_opts)
    render_s = time.perf_counter() - w0
    base = SlamOptions()
    opts = dataclasses.replace(
        base,
        init=dataclasses.replace(base.init, min_wait_s=seq_opts.hold_s + seq_opts.lift_s),
        scale=ScaleOptions(method="fixed_baseline", baseline_m=seq_opts.lift_m),
        optimiser=OptimiserOptions(mode="thread"),
        p_CinB=seq.p_CinB, use_frame_capture_time=True,
    )
    slam = VisualInertialSlam(seq.camera, opts, np.random.default_rng(seed))
    try:
        poses = run_sequence(slam, seq)
    finally:
        slam.close()
    stats = slam.stats
    done = [s for s in stats if "total" in s.ms]
    tracked = [s for s in done if s.state == "tracking"]
    kf = [s for s in tracked if s.keyframe]
    summary = slam.summary()
    stages = sorted({k for s in tracked for k in s.ms})
    return {
        "sequence": {"frames": len(seq.frames), "duration_s": duration_s, "render_s": render_s},
        "image": [576, 720],
        "poses": len(poses),
        "frame_ms": _stats([s.ms["total"] for s in done]),
        "frame_cpu_ms": _stats([s.ms["cpu"] for s in done if "cpu" in s.ms]),
        "tracking_frame_ms": _stats([s.ms["total"] for s in tracked]),
        "tracking_frame_cpu_ms": _stats([s.ms["cpu"] for s in tracked]),
        "keyframe_frame_ms": _stats([s.ms["total"] for s in kf]),
        "merge_wait_ms_max": float(max((s.ms.get("merge", 0.0) for s in done), default=0.0)),
        "stage_ms_mean_tracking": {k: float(np.mean([s.ms[k] for s in tracked if k in s.ms]))
                                   for k in stages},
        "per_frame_mean": summary.get("per_frame_mean"),
        "gating_compared_frac": summary.get("gating_compared_frac"),
        "keyframes": summary["keyframes"],
        "ba_runs": summary["ba_runs"],
        "ba_ms": summary.get("ba_ms"),
        "budget_ms": {"p50": 20.0, "p95": 40.0},
        "load_avg_1min_after": round(os.getloadavg()[0], 2),
    }


if __name__ == "__main__":
    print(json.dumps(bench_vislam(), indent=2))
