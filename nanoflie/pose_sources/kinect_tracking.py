"""The Kinect estimator pipeline: depth frames and onboard telemetry in, controller poses out.

:class:`KinectPipeline` runs :class:`KinectTracker` on each received depth frame with the
onboard attitude (and, with ``filter.prediction: imu``, the accelerometer) that arrived through
the telemetry, and decides what the controller gets: the pose named by ``control``, the start
pose before the first detection (``takeoff_prior``), and with ``output_hz`` > 0 the filter's
prediction between frames. It knows nothing of the world: the frames come from a
:class:`~nanoflie.core.ports.SensorStream`, simulated or a real Kinect.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.core.errors import ScenarioError
from nanoflie.core.messages import Attitude, DepthFrame, ImuSample, PoseEstimate
from nanoflie.estimation.kinect.options import KinectTrackerOptions
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.scenario.kinect_source import KinectSourceOptions, scaled_intrinsics
from nanoflie.sim.sensors.kinect import kinect_mount

if TYPE_CHECKING:
    from nanoflie.scenario import Scenario


def tracker_options(opts: KinectSourceOptions) -> KinectTrackerOptions:
    """The tracker options with mode, intrinsics and (from the mount) the extrinsic filled in."""
    k = scaled_intrinsics(opts)
    det = opts.tracker.detector
    det = replace(det, intrinsics=k, downsample=max(1, det.downsample // opts.downscale))
    tr = replace(opts.tracker, mode=opts.mode, detector=det)
    if opts.extrinsic_from_mount:
        T = kinect_mount(opts.mount, opts.height_m, opts.xy_m).T_KtoW
        tr = replace(tr, T_KtoW=tuple(float(v) for v in T.ravel()))
    return tr


def check_background_time(sc: Scenario, tr: KinectTrackerOptions) -> None:
    """The background must be learnt before the take-off starts (the vehicle then moves)."""
    o = sc.pose_source.kinect
    to = sc.mission.takeoff
    t_bg = tr.background.n_frames / o.rate_hz
    if o.control != "truth" and t_bg > to.wait_calibration_s + 1e-9:
        raise ScenarioError(
            f"the Kinect background takes {t_bg:.2f} s ({tr.background.n_frames}"
            f" frames at {o.rate_hz:g} Hz) but the take-off starts at "
            f"{to.wait_calibration_s:g} s: raise wait_calibration_s or lower "
            "pose_source.kinect.tracker.background.n_frames",
            key="mission.takeoff.wait_calibration_s",
        )


@dataclass
class KinectStep:
    """What one depth frame gave: the tracker's poses, its detections, the controller's poses."""

    poses: list[PoseEstimate] = field(default_factory=list)
    result: Any = None  # the tracker's DetectionResult; None while learning the background
    deliver: list[PoseEstimate] = field(default_factory=list)


class KinectPipeline:
    """Tracker, take-off prior and between-frame prediction (see module docstring).

    ``p_start``: the pose the controller gets before the first detection. ``delivers``: False
    when the controller flies on another source (``control: truth``) and the tracker is only
    evaluated.
    """

    def __init__(
        self, opts: KinectSourceOptions, tracker_opts: KinectTrackerOptions, p_start: np.ndarray,
        gravity: float,
    ) -> None:  # fmt: skip
        self.opts = opts
        self.tracker = KinectTracker(tracker_opts, gravity)
        self.delivers = opts.control != "truth"
        self._p_start = np.asarray(p_start, float).copy()
        upsample = opts.output_hz > 0.0 and opts.control == "filtered"
        self._output_period = 1.0 / opts.output_hz if upsample else float("inf")
        self.next_output_t = self._output_period
        self._detected = False
        self.counts = {
            "background_frames": 0,
            "prior_poses": 0,
            "predicted_poses": 0,
            "processed": 0,
            "size_rejected": 0,
            "filter_rejected": 0,
        }
        self.tracker_ms: list[float] = []

    # ------------------------------------------------------------------ telemetry
    def feed_telemetry(self, messages: list[object]) -> None:
        # attitudes first: an IMU sample is rotated by the attitude at its time
        for m in messages:
            if isinstance(m, Attitude):
                self.tracker.feed(m)
        if self.tracker.imu is not None:
            for m in messages:
                if isinstance(m, ImuSample):
                    self.tracker.feed(m)

    # ------------------------------------------------------------------ frames
    def on_frame(self, frame: DepthFrame, t: float) -> KinectStep:
        """Track ``frame`` (received by ``t``); the poses and what the controller gets."""
        c = self.counts
        t0 = time.perf_counter()
        poses = self.tracker.feed(frame)
        ms = 1e3 * (time.perf_counter() - t0)
        if not self.tracker.background.ready or not poses:
            c["background_frames"] += 1
            return KinectStep(deliver=self._prior(t))
        c["processed"] += 1
        self.tracker_ms.append(ms)
        res = self.tracker.last_result
        assert res is not None
        c["size_rejected"] += len(res.rejected)
        f = self.tracker.filter
        updated = f.t_last_update is not None and f.t_last_update == frame.t_capture
        c["filter_rejected"] += len(res.detections) - int(updated)
        step = KinectStep(poses=poses, result=res)
        if not self.delivers:
            return step
        ctrl = {p.source: p for p in poses}[f"kinect_{self.opts.control}"]
        if ctrl.valid:
            self._detected = True
            step.deliver = [ctrl]
        else:
            step.deliver = self._prior(t)
        return step

    def track_position(self, t_capture: float) -> np.ndarray | None:
        """The filter's estimate at the frame's capture time, without the output lead."""
        f = self.tracker.filter
        if self.opts.mode == "raw" or not f.valid_at(t_capture):
            return None
        return f.predict_position(t_capture)

    def _prior(self, t: float) -> list[PoseEstimate]:
        if self._detected or not self.opts.takeoff_prior or not self.delivers:
            return []
        self.counts["prior_poses"] += 1
        q = self.tracker.attitude_at(t)
        return [
            PoseEstimate(
                t=t,
                p_BinW=self._p_start.copy(),
                q_WtoB_wxyz=q,
                source="kinect_prior",
                valid=True,
                t_receive=t,
            )
        ]

    # ------------------------------------------------------------------ between frames
    def on_output_tick(self, t: float, delivered: bool) -> list[PoseEstimate]:
        """At the ``output_hz`` clock: the filter's prediction, unless a frame's pose went out."""
        if t < self.next_output_t - 1e-9:
            return []
        while self.next_output_t <= t + 1e-9:
            self.next_output_t += self._output_period
        return [] if delivered else self._predicted(t)

    def _predicted(self, t: float) -> list[PoseEstimate]:
        """The filter's pose at ``t + output_lead_s`` from the frames received by ``t``."""
        if not self._detected:
            return []
        t_out = t + self.tracker.opts.filter.output_lead_s
        if not self.tracker.filter.valid_at(t_out):
            return []
        self.counts["predicted_poses"] += 1
        return [
            PoseEstimate(
                t=t_out,
                p_BinW=self.tracker.filter_position(t_out, t),
                q_WtoB_wxyz=self.tracker.attitude_at(t_out),
                source="kinect_filtered",
                valid=True,
                t_receive=t,
            )
        ]
