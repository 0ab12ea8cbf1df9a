"""Segments (vislam/segments.py) and the honest outcome of a run (sources/vislam_segments.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from nanoflie.analysis.trajectory import Trajectory
from nanoflie.estimation.vislam.segments import SegmentLog
from nanoflie.pose_sources.vislam_segments import (
    by_map,
    coverage,
    outcome_notes,
    pooled_ate,
    score_segments,
)

pytestmark = pytest.mark.unit


def _log() -> SegmentLog:
    log = SegmentLog()
    log.start(0.0, 0, "first map")
    log.poses([0.1, 0.2, 0.3, 0.4])
    log.lost()
    log.end(0.5, "lost")
    log.start(0.7, 0, "relocalised")
    log.poses([0.7, 0.8, 0.9])
    log.end(1.0, "new map")
    log.start(1.5, 1, "new map")
    log.poses([1.6, 1.7, 1.8, 1.9])
    return log


def test_segment_log_counts_maps_and_spans() -> None:
    log = _log()
    rows = log.summary()
    assert [r["how"] for r in rows] == ["first map", "relocalised", "new map"]
    assert [r["ended"] for r in rows] == ["lost", "new map", "end of run"]
    assert rows[0]["t_first_pose"] == 0.1 and rows[0]["t_last_pose"] == 0.4
    assert rows[0]["lost_frames"] == 1 and rows[2]["poses"] == 4
    assert log.new_maps == 1
    maps = by_map(rows)
    assert [(m["map"], m["t_first_pose"], m["t_last_pose"]) for m in maps] == [
        (0, 0.1, 0.9), (1, 1.6, 1.9)]


def _pose(t: float, p) -> SimpleNamespace:
    return SimpleNamespace(t=t, p_BinW=np.asarray(p, float),
                           q_WtoB_wxyz=np.array([1.0, 0.0, 0.0, 0.0]))


def test_each_map_is_scored_in_its_own_frame_and_scale() -> None:
    t = np.round(np.arange(0.0, 2.0, 0.1), 6)
    p = np.stack([np.sin(t), np.cos(2 * t), 0.1 * t], axis=1)
    gt = Trajectory(t, p, np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1)))
    # map 0 is shifted, map 1 at half scale and shifted elsewhere: each exact in its own frame
    poses = [_pose(x, q + [1.0, 0.0, 0.0]) for x, q in zip(t[:10], p[:10], strict=True)]
    poses += [_pose(x, 0.5 * q - [3.0, 0.0, 0.0]) for x, q in zip(t[12:], p[12:], strict=True)]
    segs = [{"index": 0, "map": 0, "how": "first map", "ended": "new map",
             "t_first_pose": 0.0, "t_last_pose": 0.9},
            {"index": 1, "map": 1, "how": "new map", "ended": "end of run",
             "t_first_pose": 1.2, "t_last_pose": 1.9}]
    rows = score_segments(gt, poses, segs)
    assert rows[0]["ate_se3"]["rmse_cm"] < 1e-6
    assert rows[1]["ate_sim3"]["rmse_cm"] < 1e-6 and rows[1]["ate_se3"]["rmse_cm"] > 1.0
    assert rows[1]["scale_error_pct"] == pytest.approx(-50.0, abs=0.01)  # half size
    pooled = pooled_ate(rows, "sim3")
    assert pooled["n"] == len(poses) and pooled["segments"] == 2 and pooled["rmse_cm"] < 1e-6


def test_outcome_notes_say_what_happened() -> None:
    frames = [(int(x * 1e9), None) for x in np.arange(0.0, 2.0, 0.1)]
    poses = [_pose(x, [0, 0, 0]) for x in np.arange(1.5, 2.0, 0.1)]
    cov = coverage(frames, poses)
    assert cov["pose_frac"] == pytest.approx(0.25) and cov["span_frac"] < 0.25
    summary = {"segments": _log().summary(), "new_maps": 1,
               "scale": {"imu": {"ok": False, "factor": 0.5, "factor_std": 0.4,
                                 "reason": "scale not observable yet"}}}
    outcome = {"status": "lost", "t_lost": 1.95, "reason": "lost track at t = 1.95 s"}
    notes = outcome_notes(outcome, summary, cov, 0.85)
    text = "\n".join(notes)
    assert "map built, scale not observable (0.5 +/- 0.4" in text
    assert "lost at t = 0.50 s (segment 0), relocalised" in text
    assert "lost at t = 1.00 s (segment 1), started a new map" in text
    assert "lost at t = 1.95 s, not recovered" in text
    assert "re-initialised 1 time" in text
    assert "poses for only 25 % of the frames (5 of 20)" in text
    full = coverage(frames, [_pose(x, [0, 0, 0]) for x in np.arange(0.0, 2.0, 0.1)])
    assert outcome_notes({"status": "ok"}, {}, full, 0.85) == []
    assert math.isclose(full["span_frac"], 1.0)
