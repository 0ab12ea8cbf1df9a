"""The outcome of a VI-SLAM run on a dataset, told honestly: segments, coverage, what happened.

* :func:`score_segments`: each segment of the estimator (a stretch tracked between losses,
  vislam/segments.py) scored on its own poses against the ground truth, after SE(3) and
  Sim(3) alignment (evo's ``-a`` and ``-as``); with ``by_map`` the segments of one map are
  scored together (one frame and scale). The run's ATE over several maps pools the per-map
  aligned errors (the RMSE over every pose, each map aligned on its own).
* :func:`coverage`: how much of the run has poses: the fraction of frames and of the time span.
* :func:`outcome_notes`: the sentences that say what happened, for stderr and ``metrics.json``:
  "no motion", "map built, scale not observable (value +/- std)", "lost at t", "re-initialised
  k times", "poses for only x % of the frames".
"""

from __future__ import annotations

import math

import numpy as np


def _segment_poses(poses: list, seg: dict) -> list:
    lo, hi = seg.get("t_first_pose"), seg.get("t_last_pose")
    if lo is None or hi is None:
        return []
    return [p for p in poses if lo - 1e-9 <= p.t <= hi + 1e-9]


def by_map(segments: list[dict]) -> list[dict]:
    """One pseudo-segment per map, spanning its segments (for :func:`score_segments`)."""
    maps: dict[int, dict] = {}
    for seg in segments:
        if seg.get("t_first_pose") is None:
            continue
        m = maps.setdefault(seg["map"], {"index": seg["map"], "map": seg["map"],
                                         "how": "map", "parts": [], "ended": seg["ended"]})
        m["parts"].append(seg)
        m["ended"] = seg["ended"]
    for m in maps.values():
        m["t_first_pose"] = min(p["t_first_pose"] for p in m["parts"])
        m["t_last_pose"] = max(p["t_last_pose"] for p in m["parts"])
        del m["parts"]
    return list(maps.values())


def score_segments(gt, poses: list, segments: list[dict], max_dt: float = 0.01) -> list[dict]:
    """Per segment: index, map, poses, span, ``ate_se3`` / ``ate_sim3`` (metrics.ate) and the
    scale error (%); segments with fewer than 3 poses matched are not scored."""
    from nanoflie.analysis.metrics import ate, scale_error_pct
    from nanoflie.analysis.trajectory import Trajectory

    out = []
    for seg in segments:
        own = _segment_poses(poses, seg)
        row = {"index": seg["index"], "map": seg.get("map"), "how": seg.get("how"),
               "poses": len(own), "t_first_pose": seg.get("t_first_pose"),
               "t_last_pose": seg.get("t_last_pose"), "ended": seg.get("ended")}
        if gt is not None and len(own) >= 3:
            est = Trajectory(np.array([p.t for p in own]), np.array([p.p_BinW for p in own]),
                             np.array([p.q_WtoB_wxyz for p in own]))
            try:
                row["ate_se3"] = ate(gt, est, align="se3", max_dt=max_dt)
                row["ate_sim3"] = ate(gt, est, align="sim3", max_dt=max_dt)
                row["scale_error_pct"] = scale_error_pct(row["ate_sim3"]["scale"])
            except ValueError as exc:  # too few poses matched in time
                row["not_scored"] = str(exc)
        out.append(row)
    return out


def pooled_ate(rows: list[dict], align: str) -> dict | None:
    """RMSE and max over every scored pose, each segment aligned on its own."""
    scored = [r[f"ate_{align}"] for r in rows if f"ate_{align}" in r]
    if not scored:
        return None
    n = sum(a["n"] for a in scored)
    rmse = math.sqrt(sum(a["rmse_cm"] ** 2 * a["n"] for a in scored) / n)
    return {"rmse_cm": rmse, "max_cm": max(a["max_cm"] for a in scored), "n": n,
            "segments": len(scored)}


def coverage(frames: list, poses: list) -> dict:
    """Fraction of the frames with a pose, and of the frames' time span the poses span."""
    if not frames:
        return {"frames": 0, "poses": len(poses), "pose_frac": 0.0, "span_s": 0.0,
                "span_frac": 0.0}
    t0, t1 = frames[0][0] * 1e-9, frames[-1][0] * 1e-9
    ts = sorted({p.t for p in poses})
    span = ts[-1] - ts[0] if ts else 0.0
    total = max(t1 - t0, 1e-9)
    return {"frames": len(frames), "poses": len(ts), "pose_frac": len(ts) / len(frames),
            "span_s": span, "frames_span_s": t1 - t0, "span_frac": min(span / total, 1.0)}


def outcome_notes(outcome: dict, summary: dict, cov: dict, min_coverage: float) -> list[str]:
    """What happened, one sentence each (module docstring)."""
    notes = []
    if outcome.get("reason", "").startswith("no motion"):
        notes.append(outcome["reason"])
    imu = summary.get("scale", {}).get("imu")
    if imu and not imu.get("ok", False) and math.isfinite(imu.get("factor", math.nan)):
        notes.append(f"map built, scale not observable ({imu['factor']:.3g} +/- "
                     f"{imu.get('factor_std', math.inf):.2g}, relative to the provisional "
                     f"scale): {imu.get('reason', '')}")
    elif imu and imu.get("pending") and not imu.get("tries"):
        notes.append("map built, no IMU scale yet at the end of the run (its poses are "
                     "held until the scale comes)")
    for seg in summary.get("segments", []):
        if seg.get("t_end") is None:
            continue
        if seg.get("ended") in ("new map", "lost"):
            then = "started a new map" if seg["ended"] == "new map" else "relocalised"
            notes.append(f"lost at t = {seg['t_end']:.2f} s (segment {seg['index']}), {then}")
        elif seg.get("ended") == "frame gap":
            notes.append(f"no frames after t = {seg['t_end']:.2f} s (segment "
                         f"{seg['index']}), tracked again after the gap")
    if outcome.get("status") == "lost" and outcome.get("t_lost") is not None:
        notes.append(f"lost at t = {outcome['t_lost']:.2f} s, not recovered")
    k = summary.get("new_maps", 0)
    if k:
        notes.append(f"re-initialised {k} time{'s' if k != 1 else ''}")
    if cov["frames"] and cov["pose_frac"] < min_coverage:
        notes.append(f"poses for only {100 * cov['pose_frac']:.0f} % of the frames "
                     f"({cov['poses']} of {cov['frames']}), spanning "
                     f"{100 * cov['span_frac']:.0f} % of the run")
    return notes
