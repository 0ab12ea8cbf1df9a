"""The SLAM's run summary: counts, the scale, per-stage timing and per-frame means."""

from __future__ import annotations

from typing import Any

import numpy as np


def _stats(a: np.ndarray) -> dict:
    return {"p50": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}


def slam_summary(slam: Any) -> dict:
    """Counts, per-stage timing (ms) and per-frame means of a VisualInertialSlam, for JSON."""
    stats = [s for s in slam.stats if "total" in s.ms]
    out: dict = dict(slam.counts)
    out["state"] = slam.state
    out["rejected"] = slam.rejected()
    out["outcome"] = slam.status()
    out["landmarks"] = len(slam.map.landmarks)
    out["culled"] = slam.map.culled
    out["ba_runs"] = slam.ba.runs
    if slam.ba.wall_ms:
        out["ba_ms"] = {"p50": float(np.median(slam.ba.wall_ms)),
                        "max": float(np.max(slam.ba.wall_ms))}
    if slam.scale is not None:
        out["scale"] = slam.scale_summary()
    segments = slam.segments.summary()
    if segments and not segments[-1]["scale"]:
        segments[-1]["scale"] = out.get("scale", {})
    out["segments"] = segments
    out["new_maps"] = slam.segments.new_maps
    if slam.init_gyro_parallax_deg is not None:
        out["init_gyro_parallax_deg"] = slam.init_gyro_parallax_deg
    if stats:
        total = np.array([s.ms["total"] for s in stats])
        out["frame_ms"] = _stats(total)
        cpu = np.array([s.ms["cpu"] for s in stats if "cpu" in s.ms])
        if len(cpu):
            out["frame_cpu_ms"] = _stats(cpu)  # this thread's CPU time: load-independent
        stages = sorted({k for s in stats for k in s.ms})
        out["stage_ms_mean"] = {k: float(np.mean([s.ms[k] for s in stats if k in s.ms]))
                                for k in stages}
        tracked = [s for s in stats if s.state == "tracking"]
        if tracked:
            out["per_frame_mean"] = {
                k: float(np.mean([getattr(s, k) for s in tracked]))
                for k in ("features", "matches", "inliers")}
            comp = sum(s.compared for s in tracked)
            poss = sum(s.possible for s in tracked)
            out["gating_compared_frac"] = comp / poss if poss else None
    return out
