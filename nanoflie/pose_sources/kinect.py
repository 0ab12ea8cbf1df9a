"""The Kinect tracker as a flight source (``pose_source.kind: kinect``).

The source is assembled from three parts:

* a depth stream (``streams.depth``, a :class:`~nanoflie.core.ports.SensorStream` of
  :class:`DepthFrame`): in simulation :class:`~nanoflie.pose_sources.sim_streams.SimDepthStream`
  renders a frame every 1 / ``rate_hz`` s, which reaches the host ``lag_s`` later;
  :meth:`KinectFlightSource.prepare_mjcf` adds the Kinect camera, the optional paper marker on
  the vehicle and the clutter objects to the world before it is compiled
  (:mod:`nanoflie.pose_sources.kinect_world`);
* the estimator pipeline (:class:`~nanoflie.pose_sources.kinect_tracking.KinectPipeline`):
  :class:`KinectTracker` on each received frame with the onboard attitude that arrived through
  :meth:`feed_telemetry` (eq. 4.29). The pose named by ``control`` goes to the controller;
  before the first detection (the vehicle stands on the floor, inside the background) the
  controller gets the start pose, so the take-off ramp lifts the vehicle into view
  (``takeoff_prior``). With ``control: filtered`` and ``output_hz`` > 0 the filter's
  prediction (from the frames received so far) is also delivered between frames, at that rate;
* the scoring (:class:`~nanoflie.pose_sources.kinect_scoring.KinectScoring`): with ``mode: both``
  the pose not flown on is scored against the truth in the same run (:meth:`diagnostics`).

With ``control: truth`` the controller gets the poses of ``streams.mocap``.

Observers receive ``ctx.emit("kinect", t_capture, t_receive=, depth=, detections=, poses=,
overlay=)`` per processed frame (the overlay is drawn only when someone watches or saves).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from nanoflie.analysis.metrics import frame_time_stats
from nanoflie.core.messages import DepthFrame, PoseEstimate
from nanoflie.estimation.kinect.overlay import draw_detections
from nanoflie.pose_sources.kinect_scoring import RANGE_BINS_M, KinectScoring
from nanoflie.pose_sources.kinect_tracking import (
    KinectPipeline,
    check_background_time,
    tracker_options,
)
from nanoflie.pose_sources.kinect_world import (
    CAMERA,
    CLUTTER_PREFIX,
    prepare_kinect_mjcf,
    track_position,
)
from nanoflie.pose_sources.sim_streams import sim_streams
from nanoflie.pose_sources.streams import SourceStreams, require_stream, world_gravity
from nanoflie.pose_sources.truth_log import finite_truth
from nanoflie.scenario.kinect_source import (
    KinectSourceOptions,
    OverlayOptions,
    scaled_intrinsics,
)
from nanoflie.sim.sensors.kinect import kinect_mount

if TYPE_CHECKING:
    from nanoflie.pose_sources.context import FlightContext
    from nanoflie.scenario import Scenario

__all__ = [
    "CAMERA",
    "CLUTTER_PREFIX",
    "RANGE_BINS_M",
    "KinectFlightSource",
    "scaled_intrinsics",
    "track_position",
    "tracker_options",
]


class KinectOverlay:
    """The detection overlay of a frame: to the observers, and every N-th to a PNG file."""

    def __init__(self, opts: OverlayOptions, ctx: FlightContext) -> None:
        self.opts = opts
        self._ctx = ctx
        self.dir = Path(opts.dir) if opts.dir else None
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
        self.saved = 0

    def emit(self, frame: DepthFrame, res: Any, poses: list[PoseEstimate], processed: int) -> None:
        """Frame number ``processed`` (from 1) was tracked with result ``res``."""
        save = self.dir is not None and (processed - 1) % self.opts.every == 0
        if not (self._ctx.observers or save):
            return
        img = draw_detections(
            frame.depth_m, res.detections, res.chosen, res.foreground, res.rejected
        )
        if save:
            assert self.dir is not None
            cv2.imwrite(str(self.dir / f"kinect_{frame.seq:05d}.png"), img)
            self.saved += 1
        self._ctx.emit(
            "kinect",
            frame.t_capture,
            t_receive=frame.t_receive,
            depth=frame.depth_m,
            detections=res,
            poses=poses,
            overlay=img,
        )


class KinectFlightSource:
    """Depth stream -> Kinect tracker -> poses, scored against the truth (module docstring)."""

    name = "kinect"

    @classmethod
    def prepare_mjcf(cls, scenario: Scenario, mjcf_root: Any) -> None:
        prepare_kinect_mjcf(scenario, mjcf_root)

    def __init__(self, ctx: FlightContext, streams: SourceStreams | None = None) -> None:
        from nanoflie.pose_sources.mocap import MocapFlightSource

        sc = ctx.scenario
        o: KinectSourceOptions = sc.pose_source.kinect
        self.opts = o
        tr = tracker_options(o)
        check_background_time(sc, tr)
        self.streams = sim_streams(ctx, "kinect") if streams is None else streams
        self.depth = require_stream(self.streams, "depth", "kinect", "the frames it tracks")
        self._mocap = MocapFlightSource(ctx, self.streams) if o.control == "truth" else None
        self.pipeline = KinectPipeline(o, tr, _start_position(ctx), world_gravity(ctx))
        self.tracker = self.pipeline.tracker
        to = sc.mission.takeoff
        T_KtoW_true = kinect_mount(o.mount, o.height_m, o.xy_m).T_KtoW
        self.scoring = KinectScoring(o, ctx.truth, to.wait_calibration_s + to.ramp_s, T_KtoW_true)
        self.overlay = KinectOverlay(o.overlay, ctx)

    # ------------------------------------------------------------------ scheduling
    def next_event_t(self) -> float:
        t = min(self.depth.next_event_t(), self.pipeline.next_output_t)
        if self._mocap is not None:
            t = min(t, self._mocap.next_event_t())
        return t

    def advance(self, t: float) -> list[PoseEstimate]:
        self.scoring.truth.sample()
        out: list[PoseEstimate] = []
        for frame in self.depth.poll(t):
            out.extend(self._on_frame(frame, t))
        if self._mocap is not None:
            out.extend(self._mocap.advance(t))
        out.extend(self.pipeline.on_output_tick(t, bool(out)))
        return out

    def _on_frame(self, frame: DepthFrame, t: float) -> list[PoseEstimate]:
        step = self.pipeline.on_frame(frame, t)
        if step.result is not None:
            track = self.pipeline.track_position(frame.t_capture)
            self.scoring.on_frame(frame, step.poses, step.result, self.tracker, track)
            self.overlay.emit(frame, step.result, step.poses, self.pipeline.counts["processed"])
        return step.deliver

    def feed_telemetry(self, messages: list[object]) -> None:
        self.pipeline.feed_telemetry(messages)

    # ------------------------------------------------------------------ results
    def diagnostics(self) -> dict[str, Any]:
        o = self.opts
        c = self.pipeline.counts
        tracker_ms = self.pipeline.tracker_ms
        render_ms = getattr(self.depth, "render_ms", None)
        out: dict[str, Any] = {
            "mode": o.mode,
            "control": o.control,
            "rate_hz": o.rate_hz,
            "lag_s": o.lag_s,
            "resolution": list(o.resolution),
            "background_frames": c["background_frames"],
            "prior_poses": c["prior_poses"],
            "predicted_poses": c["predicted_poses"],
            "detection": self.scoring.detection_stats(self.tracker),
            "size_rejected": c["size_rejected"],
            "filter_rejected": c["filter_rejected"] if o.mode != "raw" else None,
            "tracker_ms": frame_time_stats(tracker_ms) if tracker_ms else None,
            "render_ms": frame_time_stats(render_ms) if render_ms else None,
            "overlays_saved": self.overlay.saved,
        }
        if o.mode in ("raw", "both"):
            out["raw"] = self.scoring.pose_errors("kinect_raw")
        if o.mode in ("filtered", "both"):
            out["filtered"] = self.scoring.pose_errors("kinect_filtered")
        return out

    def close(self) -> None:
        self.streams.close()


def _start_position(ctx: FlightContext) -> np.ndarray:
    """Where the vehicle rests at the start: the truth then, else the scenario's start."""
    s = ctx.truth()
    if finite_truth(s):
        return np.asarray(s[1], float).copy()
    return np.asarray(ctx.scenario.world.start_p, float)
