"""The VI-SLAM as a flight source: the onboard PAL camera's frames through the SLAM.

The source is assembled from three parts:

* the camera stream (``streams.frames``, :class:`CameraFrame` messages): in simulation
  :class:`~nanoflie.pose_sources.sim_streams.SimPalStream` renders frame k's older field at
  ``start_s + k / fps`` and the newer one ``field_dt`` (20 ms) later, which is the frame's
  capture time; the frame reaches the host after the drawn capture lag;
* the estimator pipeline (:class:`~nanoflie.pose_sources.vislam_pipeline.VislamPipeline`): the SLAM
  runs on each frame when it arrives, and its pose is handed to the controller
  ``processing_latency_s`` later, or propagated by the lag compensation (``predict``);
  ``streams.ground_baro`` (the base-station barometer, optional) sharpens the barometric scale;
* the scoring (:class:`~nanoflie.pose_sources.vislam_scoring.VislamScoring`): the SLAM's poses
  against the true pose at each frame's capture time, where a truth exists.

Poses are in the world frame: the SLAM frame (gravity-aligned by the onboard attitude, origin
at the first keyframe) moved so that the first keyframe's body is where the vehicle was placed
at the start (the scenario's start pose, as it rests on the floor at t = 0), turned by
``world.start_yaw_deg`` minus the onboard yaw then (``anchor_to_start``); see
:mod:`nanoflie.estimation.vislam.manager`. The first keyframe must be taken before the vehicle
moves (``start_s`` before the take-off).

With ``control_from: mocap`` the controller gets the poses of ``streams.mocap`` while the SLAM
runs open loop; with ``bootstrap: mocap`` it gets them until the SLAM has initialised. The
scored poses (:meth:`VislamFlightSource.scored_estimates`) are always the SLAM's own.

On hardware (a frame stream with a ``flight_time`` clock, as
:class:`~nanoflie.hardware.stream_readers.VideoFrameStream`) the SLAM runs on a worker thread
(:mod:`nanoflie.pose_sources.vislam_worker`), and frames captured before ``start_s`` are not fed:
the stream starts at the flight origin, and the first keyframe must have the barometer's
window behind it, as the simulated camera's first frame at ``start_s`` has.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.core.messages import CameraFrame, PoseEstimate
from nanoflie.pose_sources.sim_streams import sim_streams
from nanoflie.pose_sources.streams import SourceStreams, require_stream, world_gravity
from nanoflie.pose_sources.vislam_pipeline import (
    VislamPipeline,
    VislamStep,
    camera_intrinsics,
    slam_options_for,
)
from nanoflie.pose_sources.vislam_scoring import SCORE_FROM_S, VislamScoring

if TYPE_CHECKING:
    from nanoflie.pose_sources.context import FlightContext

__all__ = ["SCORE_FROM_S", "VislamFlightSource", "slam_options_for"]


class VislamFlightSource:
    """Camera frames -> VI-SLAM -> poses (or mocap poses, with the SLAM scored open loop)."""

    def __init__(self, ctx: FlightContext, streams: SourceStreams | None = None) -> None:
        from nanoflie.pose_sources.mocap import MocapFlightSource

        self.ctx = ctx
        self.options = vo = ctx.scenario.pose_source.vislam
        self.streams = sim_streams(ctx, "vislam") if streams is None else streams
        self.frames = require_stream(self.streams, "frames", "vislam", "the frames it maps")
        self.camera = getattr(self.frames, "camera", None)  # the simulated PAL camera
        self.slam_options = slam_options_for(ctx)
        ground_baro = self.streams.ground_baro if vo.reference_baro else None
        clock = getattr(self.frames, "flight_time", None)  # the wall clock of a hardware stream
        self.pipeline = VislamPipeline(
            vo, self.slam_options, camera_intrinsics(self.frames, vo), ctx.rngs.estimator,
            world_gravity(ctx), ground_baro, clock,
        )  # fmt: skip
        self.before_start = 0  # hardware frames captured before start_s, not fed
        self._slam_flying = False  # on the wall clock: the SLAM's poses reached the controller
        self.slam = self.pipeline.slam
        self.predictor = self.pipeline.predictor
        needs_mocap = vo.control_from == "mocap" or vo.bootstrap == "mocap"
        self.mocap = MocapFlightSource(ctx, self.streams) if needs_mocap else None
        self.name = "vislam" if vo.control_from == "vislam" else "mocap (vislam open loop)"
        self.scoring = VislamScoring(ctx.truth, self.frames)

    # --- schedule ---------------------------------------------------------------------------
    def next_event_t(self) -> float:
        t = min(self.frames.next_event_t(), self.pipeline.next_event_t())
        if self.mocap is not None:
            t = min(t, self.mocap.next_event_t())
        return t

    def advance(self, t: float) -> list[PoseEstimate]:
        self.scoring.sample()
        for frame in self.frames.poll(t):
            if frame.t_capture < self.options.start_s:  # (never in simulation)
                self.before_start += 1
                continue
            step = self.pipeline.on_frame(frame)
            if step is not None:
                self._on_step(frame, step)
        for frame, step in self.pipeline.finished():
            self._on_step(frame, step)
        out, arrived = self.pipeline.deliver(t)
        if self.predictor is not None:
            self.scoring.prediction_truth.sample()
        out.extend(self.pipeline.outputs(t, arrived))
        mocap = self.mocap.advance(t) if self.mocap is not None else []
        if self.options.control_from == "mocap":
            return mocap
        if self.options.bootstrap == "mocap" and self._bootstrapping(out):
            return mocap
        return out

    def _bootstrapping(self, out: list[PoseEstimate]) -> bool:
        """Whether the mocap bootstrap still flies: until the SLAM has initialised, and on
        the wall clock until its first pose reaches the controller (the first map's
        optimisation may take longer than a pose may be old to be predicted from)."""
        if self.pipeline.worker is None or self._slam_flying:
            return self.pipeline.slam_state == "init"
        self._slam_flying = bool(out) and self.pipeline.slam_state != "init"
        return not self._slam_flying

    def _on_step(self, frame: CameraFrame, step: VislamStep) -> None:
        self.scoring.on_frame(frame, step)
        if self.ctx.observers:
            st = step.stats
            self.ctx.emit(
                "vislam",
                frame.t_capture,
                frame=frame,
                state=st.state,
                features=step.features,
                timing=dict(st.ms),
                pose=step.raw[0] if step.raw else None,
            )

    def feed_telemetry(self, messages: list[object]) -> None:
        self.pipeline.feed_telemetry(messages)

    # --- results ----------------------------------------------------------------------------
    def scored_estimates(self) -> list[PoseEstimate]:
        """The SLAM's own poses (not the bootstrap or mocap poses the controller may get)."""
        return sorted(self.scoring.slam_poses, key=lambda p: p.t)

    def score(self) -> dict[str, Any]:
        """ATE of the SLAM poses against the truth at their capture times (cm)."""
        return self.scoring.score(self.slam, self.slam_options.scale.baro_window_s)

    def diagnostics(self) -> dict[str, Any]:
        self.pipeline.stop_worker()  # the flight is over: read the SLAM from here
        d: dict[str, Any] = {"slam": self.slam.summary(), "camera": self.scoring.camera_counts()}
        d["score"] = self.score()
        if self.pipeline.slam_ms:
            a = np.array(self.pipeline.slam_ms)
            d["slam_wall_ms"] = {
                "p50": float(np.median(a)),
                "p95": float(np.percentile(a, 95)),
                "max": float(a.max()),
            }
        render_ms = getattr(self.frames, "render_ms", None)
        if render_ms:
            d["render_field_ms_mean"] = float(np.mean(render_ms))
        d["scale_method"] = self.slam_options.scale.method
        if self.pipeline.worker is not None:
            d["worker"] = {
                "dropped": self.pipeline.worker.dropped,
                "before_start": self.before_start,
            }
        if self.predictor is not None:
            d["prediction"] = self.scoring.prediction_stats(self.pipeline)
        return d

    def close(self) -> None:
        self.pipeline.close()
        self.streams.close()
