"""The VI-SLAM estimator pipeline: camera frames and onboard telemetry in, poses out.

:class:`VislamPipeline` runs :class:`VisualInertialSlam` on each received frame; its poses are
handed on ``processing_latency_s`` after the frame arrived (a modelled figure, so runs repeat
bit for bit; the measured wall time is in the diagnostics). With ``predict.mode`` other than
``off`` the controller gets the SLAM's latest pose propagated to the delivery time plus
``predict.lead_s`` (:mod:`nanoflie.estimation.vislam.predict`), with each pose or at
``predict.output_hz``. It knows nothing of the world: the frames, and the ground reference
barometer, come from :class:`~nanoflie.core.ports.SensorStream` objects, simulated or hardware.

On the wall clock (``clock`` given: the flight time now) the SLAM runs in a
:class:`~nanoflie.pose_sources.vislam_worker.SlamWorker` thread instead: :meth:`on_frame` only
hands the frame over, :meth:`finished` collects the frames done, and their poses are due when
they were ready (no modelled latency). The bundle adjustment then merges when it is done
(``optimiser.mode: thread``) instead of after a fixed number of frames, which may wait.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.rotation import quat_to_R
from nanoflie.core.messages import Attitude, Baro, CameraFrame, ImuSample, PoseEstimate
from nanoflie.core.ports import SensorStream
from nanoflie.estimation.vislam.alignment import AttitudeBuffer
from nanoflie.estimation.vislam.manager import VisualInertialSlam
from nanoflie.estimation.vislam.options import SlamOptions
from nanoflie.estimation.vislam.predict import PosePredictor
from nanoflie.pose_sources.truth_log import finite_truth
from nanoflie.pose_sources.vislam_worker import SlamWorker
from nanoflie.scenario.vislam_source import VislamSourceOptions

if TYPE_CHECKING:
    from nanoflie.pose_sources.context import FlightContext

# (delivery time, pose or None for "lost", the SLAM's velocity in W, relocalised)
Pending = tuple[float, PoseEstimate | None, np.ndarray | None, bool]


def slam_options_for(ctx: FlightContext) -> SlamOptions:
    """The SLAM options of the scenario, completed from the world and the vehicle.

    Without a simulated world (hardware) the camera's position in the body stays
    ``pose_source.vislam.slam.p_CinB`` as given, and the anchor is the scenario's start pose
    unless the truth says where the vehicle rests.
    """
    sc = ctx.scenario
    vo = sc.pose_source.vislam
    so = vo.slam
    changes: dict[str, Any] = {}
    if ctx.world is not None:
        model = ctx.world.model
        cam_id = model.camera(vo.camera_name).id
        changes["p_CinB"] = tuple(float(x) for x in model.cam_pos[cam_id])
    s = ctx.truth() if vo.anchor_to_start else None
    changes.update(start_procedure_changes(sc, s[1] if s is not None and finite_truth(s) else None))
    return dataclasses.replace(so, **changes)


def start_procedure_changes(sc: Any, p0_BinW: Any = None) -> dict[str, Any]:
    """The SlamOptions changes of the scenario's start procedure: the anchor (``p0_BinW``,
    where the vehicle rests, else ``world.start_p``) and the lift as the fixed baseline.
    ``nanoflie slam`` applies the same to a recording's ``scenario.yaml``."""
    vo = sc.pose_source.vislam
    changes: dict[str, Any] = {}
    if vo.anchor_to_start:  # where the vehicle is placed (held) before the flight starts
        p0 = sc.world.start_p if p0_BinW is None else p0_BinW
        changes["anchor_p_BinW"] = tuple(float(x) for x in p0)
        changes["anchor_yaw_deg"] = float(sc.world.start_yaw_deg)
    if vo.baseline_from_takeoff:
        lift = sc.mission.takeoff.height_m - float(sc.world.start_p[2])
        changes["scale"] = dataclasses.replace(vo.slam.scale, baseline_m=max(lift, 0.05))
    return changes


def camera_intrinsics(frames: SensorStream, vo: VislamSourceOptions) -> Any:
    """The fisheye model of the frames: the stream's own, else ``camera.camera_file``."""
    own = getattr(frames, "intrinsics", None)
    if callable(own):
        return own()
    from nanoflie.core.geometry.camera_models import FovCamera, pal_fisheye_default
    from nanoflie.core.geometry.camera_yaml import load_camera_yaml

    if not vo.camera.camera_file:
        return pal_fisheye_default()
    camera = load_camera_yaml(vo.camera.camera_file)
    if not isinstance(camera, FovCamera):
        raise ScenarioError(
            "the PAL camera needs model: fov", file=vo.camera.camera_file, key="model"
        )
    return camera


@dataclass
class VislamStep:
    """One frame through the SLAM: its own poses, the same stamped with their delivery time."""

    raw: list[PoseEstimate] = field(default_factory=list)
    poses: list[PoseEstimate] = field(default_factory=list)
    corrupt_detected: bool = False
    stats: Any = None  # the SLAM's FrameStats of the frame
    features: Any = None  # its features


class VislamPipeline:
    """SLAM, latency queue and lag-compensating predictor (see module docstring)."""

    def __init__(
        self, vo: VislamSourceOptions, slam_options: SlamOptions, intrinsics: Any,
        rng: np.random.Generator, gravity: float, ground_baro: SensorStream | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:  # fmt: skip
        self.options = vo
        if clock is not None and slam_options.optimiser.mode == "deterministic":
            # on the wall clock the bundle adjustment merges when it is done (never waited for)
            opt = dataclasses.replace(slam_options.optimiser, mode="thread")
            slam_options = dataclasses.replace(slam_options, optimiser=opt)
        self.slam = VisualInertialSlam(intrinsics, slam_options, rng)
        self.worker: SlamWorker | None = None
        if clock is not None:
            self.worker = SlamWorker(self.slam, clock, time.perf_counter)
        self.attitude = AttitudeBuffer()  # the onboard attitude, to rotate the IMU samples
        self._ground_baro = ground_baro
        self._ref_t = -np.inf
        self._out: list[Pending] = []
        self._relocs = 0
        self.latest: PoseEstimate | None = None  # the newest SLAM pose delivered
        self.slam_ms: list[float] = []
        po = vo.predict
        self.predictor: PosePredictor | None = None
        if po.mode != "off":
            self.predictor = PosePredictor(
                po.mode,
                po.velocity,
                po.max_age_s,
                po.filter_accel_sigma_m_s2,
                po.filter_meas_sigma_m,
                po.filter_gate_m,
                gravity=gravity,
            )
        self._output_period = (
            1.0 / po.output_hz if self.predictor is not None and po.output_hz > 0 else np.inf
        )
        self._next_output = 0.0 if np.isfinite(self._output_period) else np.inf
        # (delivery, target time, prediction, SLAM position, its time, every method's)
        self.predictions: list[tuple[float, float, np.ndarray, np.ndarray, float, dict]] = []
        # (SLAM pose time, the SLAM's velocity, the predictor's)
        self.velocities: list[tuple[float, np.ndarray, np.ndarray]] = []

    def next_event_t(self) -> float:
        t = self._next_output
        if self._out:
            t = min(t, self._out[0][0])
        return t

    @property
    def slam_state(self) -> str:
        """The SLAM's state after the newest frame whose result is in (init, tracking, lost)."""
        return self.slam.state if self.worker is None else self.worker.state

    # --- frames -----------------------------------------------------------------------------
    def on_frame(self, frame: CameraFrame) -> VislamStep | None:
        """Run the SLAM on a received frame and queue its poses for delivery; on the wall
        clock hand the frame to the worker instead (None: see :meth:`finished`)."""
        if self.worker is not None:
            self.worker.submit(frame)
            return None
        slam = self.slam
        w0 = time.perf_counter()
        before = slam.counts["corrupt"]
        raw = slam.feed_frame(frame)
        self.slam_ms.append((time.perf_counter() - w0) * 1e3)
        step = VislamStep(raw, [], slam.counts["corrupt"] > before, slam.stats[-1],
                          slam.last_features)  # fmt: skip
        t_ready = frame.t_receive + self.options.processing_latency_s
        self._queue(step, t_ready, slam.state, slam.velocity_W, slam.counts["relocalisations"])
        if self.predictor is not None:
            self.predictor.R_StoW = slam.R_StoW
        return step

    def finished(self) -> list[tuple[CameraFrame, VislamStep]]:
        """The frames the worker has finished since the last call, with their steps."""
        if self.worker is None:
            return []
        out = []
        for r in self.worker.results():
            self.slam_ms.append(r.wall_ms)
            step = VislamStep(r.raw, [], r.corrupt_detected, r.stats, r.features)
            self._queue(step, r.t_ready, r.state, r.v_W, r.relocalisations)
            if self.predictor is not None:
                self.predictor.R_StoW = r.R_StoW
            out.append((r.frame, step))
        return out

    def _queue(
        self, step: VislamStep, t_ready: float, state: str, v_W: np.ndarray, relocs: int
    ) -> None:
        restart = relocs != self._relocs
        self._relocs = relocs
        for p in step.raw:
            pe = PoseEstimate(p.t, p.p_BinW, p.q_WtoB_wxyz, p.source, p.valid, t_ready)
            step.poses.append(pe)
            self._out.append((t_ready, pe, v_W.copy(), restart))
        if not step.raw and state == "lost" and self.predictor is not None:
            self._out.append((t_ready, None, None, True))

    # --- delivery ---------------------------------------------------------------------------
    def deliver(self, t: float) -> tuple[list[PoseEstimate], bool]:
        """The SLAM poses due by ``t`` (none with a predictor: they feed it), and whether any."""
        out: list[PoseEstimate] = []
        arrived = False
        while self._out and self._out[0][0] <= t + 1e-9:
            _, pe, v, restart = self._out.pop(0)
            if self.predictor is None:
                out.append(pe)
            elif pe is None:  # the SLAM lost track: nothing to propagate from
                self.predictor.reset()
            else:
                if restart:
                    self.predictor.reset()
                self.predictor.on_pose(pe.t, pe.p_BinW, v)
                self.latest = pe
                self.velocities.append((pe.t, v, self.predictor.v.copy()))
                arrived = True
        return out, arrived

    def outputs(self, t: float, arrived: bool) -> list[PoseEstimate]:
        """The predictions due at ``t``: on the ``output_hz`` clock, else with each pose."""
        due = t >= self._next_output - 1e-9
        while self._next_output <= t + 1e-9:
            self._next_output += self._output_period
        if self.predictor is None:
            return []
        if due or (arrived and not np.isfinite(self._output_period)):
            return self._predicted(t)
        return []

    def _predicted(self, t: float) -> list[PoseEstimate]:
        """The latest SLAM pose propagated to ``t + lead_s``, from what was received by ``t``.

        The attitude is the SLAM's at capture (the controller uses only its yaw).
        """
        pe = self.latest
        if pe is None or self.predictor is None:
            return []
        t_out = t + self.options.predict.lead_s
        p = self.predictor.predict(t_out, t)
        if p is None:  # lost, or the newest pose is older than max_age_s: nothing, as before
            return []
        alt = {
            f"{m}_{v}": self.predictor.predict(t_out, t, m, v)
            for m in ("velocity", "imu")
            for v in ("slam", "filter")
        }
        self.predictions.append((t, t_out, p, pe.p_BinW, pe.t, alt))
        return [PoseEstimate(t_out, p, pe.q_WtoB_wxyz, f"{self.slam.name}_predicted", True, t)]

    # --- telemetry --------------------------------------------------------------------------
    def feed_telemetry(self, messages: list[object]) -> None:
        if self.worker is None:
            self.slam.feed(messages)
        else:
            self.worker.feed(messages)
        if self.predictor is not None:
            for msg in messages:  # attitudes first, as the SLAM's buffer gets them
                if isinstance(msg, Attitude):
                    self.attitude.add(msg.t, msg.q_WtoB_wxyz)
            for msg in messages:
                if isinstance(msg, ImuSample):
                    q = self.attitude.at(msg.t)
                    R = None if q is None else quat_to_R(q)
                    self.predictor.on_imu(msg.t, msg.acc_B_m_s2, R)
        if self._ground_baro is None:
            return
        for msg in messages:
            if isinstance(msg, Baro) and msg.t > self._ref_t:
                self._ref_t = msg.t
                for ref in self._ground_baro.poll(msg.t):
                    if not isinstance(ref, Baro):
                        continue
                    if self.worker is None:
                        self.slam.feed_baro(ref, reference=True)
                    else:
                        self.worker.feed_reference_baro(ref)

    def stop_worker(self) -> None:
        """Stop the wall-clock worker (the SLAM may then be read from this thread)."""
        if self.worker is not None:
            self.worker.close()

    def close(self) -> None:
        self.stop_worker()
        self.slam.close()
