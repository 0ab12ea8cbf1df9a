"""Benchmark: the VI-SLAM geometry, ms per call at tracking sizes.

Scenes use the thesis PAL fisheye (:func:`pal_fisheye_default`): 200 correspondences between
pixels drawn over the image, landmarks 1-5 m away, 0.7 px pixel noise, 30 % outliers (random
pixels), camera 1 moved 0.3 m and rotated up to 10 deg. The rotation prior is exact for the relative
two-point RANSAC (and 1 deg off with ``refine_rotation``), 1.1 deg off for the absolute pose;
the P3P case gets a 60 deg prior.
The inlier threshold is 2 px (eq. 4.18). Accuracy figures come with the timings. Times are
wall clock and thread CPU time per call, single-threaded numpy. It measures; it asserts
nothing. ``python benchmarks/bench_vislam_geometry.py`` prints JSON.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable

import numpy as np

from nanoflie.core.geometry.camera_models import pal_fisheye_default
from nanoflie.estimation.vislam import geometry as g
from nanoflie.estimation.vislam import ransac
from nanoflie.estimation.vislam.options import RelativeTranslationOptions

N_POINTS = 200
OUTLIER_FRACTION = 0.3
NOISE_PX = 0.7
THRESHOLD_PX = 2.0


def _scene(rng: np.random.Generator, cam) -> dict:
    uv0 = rng.uniform([0.0, 0.0], [cam.width - 1.0, cam.height - 1.0], (4 * N_POINTS, 2))
    X0 = cam.unproject(uv0) * rng.uniform(1.0, 5.0, (uv0.shape[0], 1))
    R = g.so3_exp(rng.normal(size=3) * math.radians(10.0) / math.sqrt(3.0))
    t = rng.normal(size=3)
    t *= 0.3 / np.linalg.norm(t)
    uv1, ok = cam.project((X0 - t) @ R)
    inside = ok & np.all((uv1 >= 0) & (uv1 <= [cam.width - 1, cam.height - 1]), axis=1)
    idx = np.flatnonzero(inside)[:N_POINTS]
    uv1 = uv1[idx] + rng.normal(scale=NOISE_PX, size=(idx.size, 2))
    out = rng.random(idx.size) < OUTLIER_FRACTION
    uv1[out] = rng.uniform([0.0, 0.0], [cam.width - 1.0, cam.height - 1.0], (int(out.sum()), 2))
    b0 = cam.unproject(uv0[idx] + rng.normal(scale=NOISE_PX, size=(idx.size, 2)))
    # camera 0 is the world frame; camera 1 is the tracked frame (R_C1toW = R, p_C1inW = t)
    return {"b0": b0, "b1": cam.unproject(uv1), "R": R, "t": t, "X0": X0[idx], "out": out}


def _time(fn: Callable[[], object], repeats: int) -> tuple[dict, list]:
    """Wall-clock and this thread's CPU ms per call (CPU time is less hit by other load)."""
    wall, cpu, outs = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        outs.append(fn())
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    w, c = np.array(wall), np.array(cpu)
    stats = {
        "wall_p50": float(np.median(w)),
        "wall_p95": float(np.percentile(w, 95)),
        "cpu_p50": float(np.median(c)),
        "cpu_p95": float(np.percentile(c, 95)),
        "cpu_max": float(c.max()),
    }
    return stats, outs


def _time_scenes(data: list[dict], fn: Callable[[dict], object]) -> tuple[dict, list]:
    """:func:`_time` of ``fn(scene)`` over the scenes in order, one call each."""
    it = iter(data)
    return _time(lambda: fn(next(it)), len(data))


def _rel_stats(outs: list) -> dict:
    ok = [(s, r) for s, r in outs if r.ok]
    err = [math.degrees(math.acos(min(1.0, float(r.t_C1inC0 @ s["t"]) / 0.3))) for s, r in ok]
    return {
        "success": len(ok) / len(outs),
        "direction_error_deg_p50": float(np.median(err)) if err else None,
        "inlier_recall_p50": float(np.median([r.inlier_mask[~s["out"]].mean() for s, r in ok]))
        if ok
        else None,
        "n_iter_p50": float(np.median([r.n_iter for _, r in outs])),
    }


def _pose_stats(outs: list) -> dict:
    ok = [(s, r) for s, r in outs if r.ok]
    pos = [float(np.linalg.norm(r.p_CinW - s["t"])) * 100.0 for s, r in ok]
    recall = [float(r.inlier_mask[~s["out"]].mean()) for s, r in ok]
    return {
        "success": len(ok) / len(outs),
        "position_error_cm_p50": float(np.median(pos)) if pos else None,
        "inlier_recall_p50": float(np.median(recall)) if recall else None,
        "used_p3p": float(np.mean([r.used_p3p for _, r in ok])) if ok else None,
        "n_iter_p50": float(np.median([r.n_iter for _, r in outs])),
    }


def _time_relative(data: list[dict], thr: float, rng: np.random.Generator) -> dict:
    """The relative two-point RANSAC with an exact prior, then 1 deg off with refine_rotation."""
    rel_ms, rel_out = _time_scenes(
        data, lambda s: (s, ransac.ransac_relative_translation(s["b0"], s["b1"], s["R"], thr, rng))
    )
    refine_opts = RelativeTranslationOptions(refine_rotation=True, prior_error_deg=1.0)
    tilt = g.so3_exp(np.radians([0.6, -0.6, 0.5]))  # a 1 deg error in the rotation prior

    def rel_refined(s: dict) -> object:
        res = ransac.ransac_relative_translation(
            s["b0"], s["b1"], tilt @ s["R"], thr, rng, refine_opts
        )
        return s, res

    relr_ms, relr_out = _time_scenes(data, rel_refined)
    return {
        "ransac_relative_translation_ms": rel_ms,
        "relative": _rel_stats(rel_out),
        "ransac_relative_translation_refine_rotation_1deg_prior_error_ms": relr_ms,
        "relative_refine_rotation_1deg_prior_error": _rel_stats(relr_out),
    }


def _time_absolute(data: list[dict], thr: float, rng: np.random.Generator) -> dict:
    """The absolute pose with a 1.1 deg prior (two-point) and a 60 deg one (P3P fallback)."""
    drift = g.so3_exp(np.radians([1.0, 0.0, -0.5]))

    def absolute(prior: np.ndarray) -> Callable[[dict], object]:
        def run(s: dict) -> object:
            return s, ransac.ransac_absolute_pose(s["b1"], s["X0"], prior @ s["R"], thr, rng)

        return run

    abs_ms, abs_out = _time_scenes(data, absolute(drift))
    p3p_ms, p3p_out = _time_scenes(data, absolute(g.so3_exp(np.radians([60.0, 0.0, 0.0]))))
    return {
        "ransac_absolute_pose_2pt_ms": abs_ms,
        "absolute_2pt": _pose_stats(abs_out),
        "ransac_absolute_pose_p3p_fallback_ms": p3p_ms,
        "absolute_p3p": _pose_stats(p3p_out),
    }


def bench_vislam_geometry(scenes: int = 60, seed: int = 0) -> dict:
    """Median / p95 ms per call and accuracy, over ``scenes`` random scenes."""
    cam = pal_fisheye_default()
    thr = g.pixel_threshold_to_error(THRESHOLD_PX, cam.fx)
    rng = np.random.default_rng(seed)
    data = [_scene(rng, cam) for _ in range(scenes)]
    ransac_rng = np.random.default_rng(seed + 1)
    relative = _time_relative(data, thr, ransac_rng)
    absolute = _time_absolute(data, thr, ransac_rng)
    tri_ms, _ = _time_scenes(
        data, lambda s: g.triangulate_midpoint(s["b0"], s["b1"], s["R"], s["t"], 1.0, 1e-3, thr)
    )
    drift = g.so3_exp(np.radians([1.0, 0.0, -0.5]))

    def refine(s: dict) -> object:
        keep = ~s["out"]
        R0 = drift @ s["R"]
        return refine.refine_pose(s["b1"][keep], s["X0"][keep], R0, s["t"] + 0.02, iterations=8)

    ref_ms, _ = _time_scenes(data, refine)
    return {
        "scenes": scenes,
        "correspondences": N_POINTS,
        "outlier_fraction": OUTLIER_FRACTION,
        "noise_px": NOISE_PX,
        "threshold_px": THRESHOLD_PX,
        **relative,
        **absolute,
        "triangulate_midpoint_ms": tri_ms,
        "refine_pose_ms": ref_ms,
        "budget_ms_per_frame_whole_slam": 20.0,
        "load_avg_1min_after": round(os.getloadavg()[0], 2),
    }


if __name__ == "__main__":
    print(json.dumps(bench_vislam_geometry(), indent=2))
