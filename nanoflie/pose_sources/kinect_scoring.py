"""Scoring of the Kinect tracker against the ground truth (the source's diagnostics).

:class:`KinectScoring` records, per tracked frame, the chosen detection in W, the filter's pose
and its estimate at the capture time, and samples the truth (``ctx.truth()``) as the flight
goes; :meth:`KinectScoring.pose_errors` and :meth:`KinectScoring.detection_stats` score them
after the flight. Without ground truth (hardware with no truth stream) the scores report the
counts only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nanoflie.core.messages import DepthFrame, PoseEstimate
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.pose_sources.truth_log import TruthFn, TruthLog
from nanoflie.scenario.kinect_source import KinectSourceOptions

RANGE_BINS_M = (0.0, 0.8, 1.0, 2.0, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)  # 0.8: Kinect minimum


def rmse_cm(e: np.ndarray) -> dict[str, float]:
    r = np.sqrt(np.mean(e**2, axis=0))
    return {
        "x": float(100 * r[0]),
        "y": float(100 * r[1]),
        "z": float(100 * r[2]),
        "xyz": float(100 * np.sqrt(np.sum(r**2))),
    }


class KinectScoring:
    """Per-frame records and the truth log; scores from ``t_airborne`` on.

    ``T_KtoW_true``: the Kinect's true pose in W (the mount), for the visibility of the vehicle.
    """

    def __init__(
        self, opts: KinectSourceOptions, truth: TruthFn, t_airborne: float, T_KtoW_true: np.ndarray
    ) -> None:
        self.opts = opts
        self.truth = TruthLog(truth)
        self._t_airborne = t_airborne
        self.T_KtoW_true = T_KtoW_true
        self.frames: list[dict[str, Any]] = []
        self.poses: dict[str, list[PoseEstimate]] = {"kinect_raw": [], "kinect_filtered": []}

    def on_frame(
        self, frame: DepthFrame, poses: list[PoseEstimate], res: Any,
        tracker: KinectTracker, track: np.ndarray | None,
    ) -> None:  # fmt: skip
        """A tracked frame: the tracker's poses and detections, the filter's ``track`` then."""
        by_source = {p.source: p for p in poses}
        for src, p in by_source.items():
            self.poses[src].append(p)
        self.frames.append(
            {
                "t_capture": frame.t_capture,
                "t_receive": frame.t_receive,
                "chosen": None if res.chosen is None else tracker.to_world(res.chosen.p_K),
                "candidates": len(res.detections),
                "rejected": len(res.rejected),
                "filtered": by_source.get("kinect_filtered"),
                "track": track,
            }
        )

    # ------------------------------------------------------------------ scores
    def pose_errors(self, src: str) -> dict[str, Any]:
        """Poses of ``src`` against the truth at their own times and at their arrival."""
        poses = [p for p in self.poses[src] if p.valid and p.t >= self._t_airborne]
        n_all = len([p for p in self.poses[src] if p.t >= self._t_airborne])
        if not poses or len(self.truth) < 2:
            return {"poses": n_all, "valid": 0}
        t = np.array([p.t for p in poses])
        t_rx = np.array([p.t_receive for p in poses])
        p = np.array([q.p_BinW for q in poses])
        e = p - self.truth.position_at(t)
        e_rx = p - self.truth.position_at(t_rx)
        norm = np.linalg.norm(e, axis=1)
        out = {
            "poses": n_all,
            "valid": len(poses),
            "rmse_cm": rmse_cm(e),
            "max_cm": float(100 * norm.max()),
            "rmse_at_arrival_cm": rmse_cm(e_rx),
            "wrong": int((norm > self.opts.wrong_position_m).sum()),
        }
        if src == "kinect_filtered":
            out["track"] = self._track_errors()
        return out

    def _track_errors(self) -> dict[str, Any]:
        """The filter's estimate at each capture time against the truth then.

        This separates following the wrong object (or coasting away from the vehicle) from the
        error of the prediction ``output_lead_s`` ahead, which ``rmse_cm`` and ``wrong`` score.
        """
        fr = [
            f for f in self.frames if f["track"] is not None and f["t_capture"] >= self._t_airborne
        ]
        if not fr:
            return {"valid": 0}
        t = np.array([f["t_capture"] for f in fr])
        e = np.array([f["track"] for f in fr]) - self.truth.position_at(t)
        norm = np.linalg.norm(e, axis=1)
        return {
            "valid": len(fr),
            "rmse_cm": rmse_cm(e),
            "max_cm": float(100 * norm.max()),
            "wrong": int((norm > self.opts.wrong_position_m).sum()),
        }

    def detection_stats(self, tracker: KinectTracker) -> dict[str, Any]:
        """Detection rate where the vehicle is visible, wrong detections, and by depth."""
        if not self.frames or len(self.truth) < 2:
            return {"frames": 0}
        tc = np.array([f["t_capture"] for f in self.frames])
        p_W = self.truth.position_at(tc)
        z, in_image, clear = self._visibility(p_W, tracker)
        det_opts = tracker.opts.detector
        in_range = in_image & (z >= det_opts.intrinsics.min_range_m) & (z <= det_opts.max_depth_m)
        has = np.array([f["chosen"] is not None for f in self.frames])
        chosen = np.array(
            [f["chosen"] if f["chosen"] is not None else np.full(3, np.nan) for f in self.frames]
        )
        err = np.linalg.norm(chosen - p_W, axis=1)
        wrong = has & ~(err <= self.opts.wrong_position_m)
        airborne = tc >= self._t_airborne
        visible = in_range & clear & airborne
        f_valid, f_wrong = self._filtered_wrong()
        bins = []
        for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:], strict=True):
            sel = in_image & clear & (z >= lo) & (z < hi) & airborne
            if sel.any():
                bins.append(
                    {
                        "depth_m": [lo, hi],
                        "frames": int(sel.sum()),
                        "detected": int((has & sel & ~wrong).sum()),
                        "wrong": int((wrong & sel).sum()),
                        "rate": float((has & sel & ~wrong).sum() / sel.sum()),
                        "filtered_valid": int((f_valid & sel).sum()),
                        "filtered_wrong": int((f_wrong & sel).sum()),
                    }
                )
        return {
            "frames": len(self.frames),
            "visible_frames": int(visible.sum()),
            "detected_visible": int((has & visible & ~wrong).sum()),
            "rate": float((has & visible & ~wrong).sum() / visible.sum())
            if visible.any()
            else None,
            "wrong": int(wrong.sum()),
            "when_not_visible": int((has & ~visible & airborne).sum()),
            "filtered_wrong": int((f_wrong & airborne).sum()),
            "by_depth": bins,
        }

    def _visibility(
        self, p_W: np.ndarray, tracker: KinectTracker
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth of the true vehicle in K, whether it is in the image, and clear of the floor."""
        T_WtoK = np.linalg.inv(self.T_KtoW_true)
        p_K = p_W @ T_WtoK[:3, :3].T + T_WtoK[:3, 3]
        k = tracker.opts.detector.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v, z = k.project(p_K)
        in_image = (z > 0) & (u >= 0) & (u <= k.width - 1) & (v >= 0) & (v <= k.height - 1)
        B = tracker.background.background
        ui = np.clip(np.rint(u), 0, k.width - 1).astype(int)
        vi = np.clip(np.rint(v), 0, k.height - 1).astype(int)
        bg_gap = np.where(in_image, B[vi, ui] - z, 0.0)
        clear = bg_gap >= tracker.opts.detector.delta_min_m + 0.05  # out of the background
        return z, in_image, clear

    def _filtered_wrong(self) -> tuple[np.ndarray, np.ndarray]:
        """Per frame: the filter gave a valid pose; that pose was wrong at its own time."""
        fp = [f["filtered"] for f in self.frames]
        f_valid = np.array([p is not None and p.valid for p in fp])
        f_err = np.full(len(fp), np.nan)
        if f_valid.any():
            idx = np.nonzero(f_valid)[0]
            f_t = np.array([fp[i].t for i in idx])
            f_p = np.array([fp[i].p_BinW for i in idx])
            f_err[idx] = np.linalg.norm(f_p - self.truth.position_at(f_t), axis=1)
        return f_valid, f_valid & ~(f_err <= self.opts.wrong_position_m)
