"""Scoring of the VI-SLAM against the ground truth (the source's diagnostics).

Each SLAM pose is paired with the true pose at its frame's capture: in simulation the camera
stream knows it exactly (``capture_truth``); otherwise it is interpolated from ``ctx.truth()``
samples (a hardware truth stream), and is NaN, so left out of the scores, without one. The
predictions of the lag compensation are scored against the truth at their target times.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.analysis.metrics import ate, scale_error_pct
from nanoflie.analysis.trajectory import Trajectory
from nanoflie.core.messages import CameraFrame, PoseEstimate
from nanoflie.core.ports import SensorStream
from nanoflie.estimation.vislam.predict import truth_velocity
from nanoflie.pose_sources.truth_log import TruthFn, TruthLog, finite_truth

if TYPE_CHECKING:
    from nanoflie.estimation.vislam.manager import VisualInertialSlam
    from nanoflie.pose_sources.vislam_pipeline import VislamPipeline, VislamStep

SCORE_FROM_S = 10.0  # prediction diagnostics: after the take-off and the SLAM's initialisation
Truth = tuple[float, np.ndarray, np.ndarray]
NAN_TRUTH_P, NAN_TRUTH_Q = np.full(3, np.nan), np.full(4, np.nan)


class VislamScoring:
    """The SLAM poses with the truth at capture, the corrupt-frame counts, the truth log."""

    def __init__(self, truth: TruthFn, frames: SensorStream) -> None:
        self._frames = frames
        self._capture: dict[int, Truth] | None = getattr(frames, "capture_truth", None)
        self._capture_log: list[Truth] = getattr(frames, "capture_truth_log", [])
        # without the camera's own record: the truth stream, to interpolate at capture
        self.history = TruthLog(truth) if self._capture is None else None
        self.prediction_truth = TruthLog(truth, min_dt_s=0.004)
        self.slam_poses: list[PoseEstimate] = []
        self.truth_at_capture: list[Truth] = []
        self.received = 0
        self.corrupt = {"corrupt_true": 0, "corrupt_detected_true": 0, "corrupt_false_alarm": 0}

    def sample(self) -> None:
        if self.history is not None:
            self.history.sample()

    def on_frame(self, frame: CameraFrame, step: VislamStep) -> None:
        """A frame went through the SLAM: count its corruption, pair its poses with the truth."""
        self.received += 1
        c, detected = self.corrupt, step.corrupt_detected
        c["corrupt_true"] += frame.corrupt
        c["corrupt_detected_true"] += frame.corrupt and detected
        c["corrupt_false_alarm"] += detected and not frame.corrupt
        truth = self._truth_at(frame)
        if truth is None:
            return
        for pe in step.poses:
            self.slam_poses.append(pe)
            self.truth_at_capture.append(truth)

    def _truth_at(self, frame: CameraFrame) -> Truth | None:
        if self._capture is not None:
            return self._capture.pop(frame.seq, None)
        assert self.history is not None
        truth = self.history.pose_at(frame.t_capture)
        if truth is None:
            truth = (frame.t_capture, NAN_TRUTH_P, NAN_TRUTH_Q)
        self._capture_log.append(truth)
        return truth

    def camera_counts(self) -> dict[str, Any]:
        """The camera's own counts (simulated: rendered, dropped_link), else frames received,
        with the corrupt frames (against their truth in simulation)."""
        own = getattr(self._frames, "counts", None)
        counts = dict(own) if own is not None else {"received": self.received}
        if self._capture is not None:
            counts.update(self.corrupt)
        else:  # hardware frames carry no corruption truth: only what the SLAM rejected
            counts["corrupt_detected"] = self.corrupt["corrupt_false_alarm"]
        return counts

    # --- the SLAM's accuracy ----------------------------------------------------------------
    def score(self, slam: VisualInertialSlam, baro_window_s: float) -> dict[str, Any]:
        """ATE of the SLAM poses against the truth at their capture times (cm)."""
        out: dict[str, Any] = {"poses": len(self.slam_poses)}
        pairs = [
            (p, tr)
            for p, tr in zip(self.slam_poses, self.truth_at_capture, strict=False)
            if finite_truth(tr)
        ]
        if len(pairs) < 3:
            return out
        order = np.argsort([p.t for p, _ in pairs], kind="stable")
        poses = [pairs[i][0] for i in order]
        truth = [pairs[i][1] for i in order]
        est = Trajectory(
            np.array([p.t for p in poses]),
            np.array([p.p_BinW for p in poses]),
            np.array([p.q_WtoB_wxyz for p in poses]),
        )
        gt = Trajectory(est.t, np.array([tr[1] for tr in truth]), np.array([tr[2] for tr in truth]))
        for align in ("none", "se3", "sim3"):
            out[f"ate_{align}"] = ate(gt, est, align=align, max_dt=1e-6)
        out["scale_error_pct"] = scale_error_pct(out["ate_sim3"]["scale"])
        out["first_pose_t"] = float(est.t[0])
        out["first_baseline"] = self._first_baseline(slam, baro_window_s)
        return out

    def _first_baseline(self, slam: VisualInertialSlam, w: float) -> dict[str, Any] | None:
        """The first two keyframes' baseline: the SLAM's against the true one (m)."""
        kfs = [slam.map.keyframes.get(i) for i in (0, 1)]
        log = [tr for tr in self._capture_log if finite_truth(tr)]
        if None in kfs or not log:
            return None
        t_log = np.array([tr[0] for tr in log])
        p_true = [log[int(np.argmin(np.abs(t_log - kf.t)))][1] for kf in kfs]
        true = p_true[1] - p_true[0]
        est = kfs[1].p_CinS - kfs[0].p_CinS
        z_log = np.array([tr[1][2] for tr in log])

        def z_mean(t: float) -> float:  # the true height over the barometer's window
            sel = (t_log >= t - w) & (t_log <= t)
            return float(np.mean(z_log[sel])) if sel.any() else float("nan")

        return {
            "slam_m": float(np.linalg.norm(est)),
            "true_m": float(np.linalg.norm(true)),
            "true_dz_m": float(true[2]),
            "true_dz_window_m": z_mean(kfs[1].t) - z_mean(kfs[0].t),
            "t": [kfs[0].t, kfs[1].t],
        }

    # --- the lag compensation ---------------------------------------------------------------
    def prediction_stats(self, pipeline: VislamPipeline) -> dict[str, Any]:
        """The predictions against the truth at their target times, and the velocities.

        ``pred_rmse_cm``: predicted position - true position at ``t + lead_s``; ``stale_rmse_cm``:
        the SLAM pose it came from against the same truth (what no prediction would give);
        velocities (m/s) against the truth at the capture time. From ``SCORE_FROM_S`` on.
        """
        predictor = pipeline.predictor
        assert predictor is not None
        out: dict[str, Any] = {
            "predicted": len(pipeline.predictions),
            "filter_starts": predictor.filter.starts,
            "filter_rebases": predictor.filter.rebases,
        }
        if len(self.prediction_truth) < 3:
            return out
        tt, pp = self.prediction_truth.positions()
        rows = [r for r in pipeline.predictions if SCORE_FROM_S <= r[1] <= tt[-1]]
        if rows:
            out.update(_prediction_errors(rows, self.prediction_truth.position_at))
        arr = [
            (p, tr[0])
            for p, tr in zip(self.slam_poses, self.truth_at_capture, strict=False)
            if p.t >= SCORE_FROM_S and p.t_receive is not None and finite_truth(tr)
        ]
        if arr:
            # the SLAM's capture time (timestamp filter) to delivery; its error against the truth
            out["capture_to_arrival_s"] = float(np.mean([p.t_receive - p.t for p, _ in arr]))
            dt = np.array([p.t - t_true for p, t_true in arr])
            out["capture_time_error_ms"] = [float(1e3 * dt.mean()), float(1e3 * dt.std())]
        vel = [r for r in pipeline.velocities if SCORE_FROM_S <= r[0] <= tt[-1]]
        if vel:
            v_true = truth_velocity(tt, pp)(np.array([r[0] for r in vel]))
            for k, name in ((1, "slam"), (2, "used")):
                e = np.array([r[k] for r in vel]) - v_true
                out[f"v_{name}_rmse_m_s"] = [float(x) for x in np.sqrt(np.mean(e**2, axis=0))]
            out["v_true_rms_m_s"] = [float(x) for x in np.sqrt(np.mean(v_true**2, axis=0))]
        return out


def _prediction_errors(rows: list[tuple], truth_at: Any) -> dict[str, Any]:
    """Errors of the predictions ``rows`` (and of the poses they came from) at their targets."""
    out: dict[str, Any] = {}
    gt = truth_at(np.array([r[1] for r in rows]))
    e_pred = np.array([r[2] for r in rows]) - gt
    e_stale = np.array([r[3] for r in rows]) - gt
    out["pred_rmse_cm"] = float(100 * np.sqrt(np.mean(np.sum(e_pred**2, axis=1))))
    out["stale_rmse_cm"] = float(100 * np.sqrt(np.mean(np.sum(e_stale**2, axis=1))))
    # less the mean error (the SLAM's own offset, which no prediction changes)
    for name, e in (("pred", e_pred), ("stale", e_stale)):
        out[f"{name}_std_cm"] = float(100 * np.sqrt(np.sum(np.var(e, axis=0))))
    # every mode / velocity on the same poses (only the flown one reached the vehicle)
    out["std_cm_by_method"] = {
        k: float(100 * np.sqrt(np.sum(np.var(np.array([r[5][k] for r in rows]) - gt, 0))))
        for k in rows[0][5]
    }
    # capture (the SLAM's time estimate) to delivery, and to the target time
    out["capture_to_delivery_s"] = float(np.mean([r[0] - r[4] for r in rows]))
    out["capture_to_target_s"] = float(np.mean([r[1] - r[4] for r in rows]))
    return out
