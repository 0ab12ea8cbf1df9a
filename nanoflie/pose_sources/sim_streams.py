"""The simulated sensor streams: rendered from ``ctx.world`` or sampled from the sim models.

Each class is a :class:`~nanoflie.core.ports.SensorStream` on the sim clock (``next_event_t`` is the
next capture or arrival); :func:`build_sim_streams` makes the ones a pose source needs. The
hardware adapters take their place on a real flight (:mod:`nanoflie.pose_sources.streams`).

Besides the messages, a simulated stream keeps what only simulation knows, which the sources
use where it exists: the render times (``render_ms``), and for the PAL camera the counts of
rendered and dropped frames and the true pose at each capture (``capture_truth``).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.core.errors import ScenarioError
from nanoflie.core.messages import Baro, CameraFrame, DepthFrame, PoseEstimate
from nanoflie.pose_sources.kinect_world import CAMERA, clutter_mocap_ids, track_position
from nanoflie.pose_sources.streams import SourceStreams
from nanoflie.pose_sources.truth_log import TruthFn
from nanoflie.scenario.kinect_source import KinectSourceOptions, kinect_rig_options
from nanoflie.sim.mocap import MocapSource
from nanoflie.sim.options import MocapOptions
from nanoflie.sim.sensors.kinect import KinectRig

if TYPE_CHECKING:
    from nanoflie.pose_sources.context import FlightContext
    from nanoflie.scenario.vislam_source import VislamSourceOptions
    from nanoflie.sim.world import World

Truth = tuple[float, np.ndarray, np.ndarray]


class SimMocapStream:
    """The motion-capture model (:class:`MocapSource`): poses sampled at ``rate_hz``, lagged."""

    def __init__(
        self, opts: MocapOptions, rng: np.random.Generator, truth: TruthFn, name: str = "mocap"
    ) -> None:
        self.name = name
        self.model = MocapSource(opts, rng, truth)

    @property
    def dropped(self) -> int:
        return self.model.dropped

    @property
    def occluded(self) -> int:
        return self.model.occluded

    def next_event_t(self) -> float:
        return min(self.model.next_sample_t, self.model.next_arrival_t())

    def poll(self, t: float) -> list[PoseEstimate]:
        if t >= self.model.next_sample_t - 1e-9:
            self.model.sample()
        return self.model.poses(t)

    def close(self) -> None:
        pass


class SimDepthStream:
    """The rendered Kinect (:class:`KinectRig`), with the clutter moved along its tracks."""

    name = "kinect"

    def __init__(self, world: World, o: KinectSourceOptions, rng: np.random.Generator) -> None:
        rig_opts = kinect_rig_options(o)
        self.rig = KinectRig(world.model, CAMERA, rig_opts, rng)
        self._data = world.data
        self._world = world
        ids = clutter_mocap_ids(world.model, len(o.clutter))
        self._clutter = [(obj.track, mid) for obj, mid in zip(o.clutter, ids, strict=True)]
        self._period = 1.0 / o.rate_hz
        self._next_capture = 0.0
        self._pending: deque[DepthFrame] = deque()
        self.render_ms: list[float] = []

    def next_event_t(self) -> float:
        t = self._next_capture
        if self._pending:
            t = min(t, self._pending[0].t_receive)
        return t

    def poll(self, t: float) -> list[DepthFrame]:
        for track, mid in self._clutter:
            self._data.mocap_pos[mid] = track_position(track, t)
        if t >= self._next_capture - 1e-9:
            t0 = time.perf_counter()
            self._world.sync()
            self._pending.append(self.rig.render(self._data))
            self.render_ms.append(1e3 * (time.perf_counter() - t0))
            while self._next_capture <= t + 1e-9:
                self._next_capture += self._period
        out = []
        while self._pending and t >= self._pending[0].t_receive - 1e-9:
            out.append(self._pending.popleft())
        return out

    def close(self) -> None:
        self.rig.close()


class SimPalStream:
    """The onboard PAL camera: two fields ``field_dt`` apart per frame, woven, then lagged.

    Frame k's older field is rendered at ``start_s + k / fps``, the newer one ``field_dt``
    later, which is the frame's capture time; the frame reaches the host after the drawn
    capture lag (or is lost on the link). ``capture_truth[seq]`` is the true pose at capture.
    """

    name = "pal"

    def __init__(
        self, world: World, vehicle: Any, vo: VislamSourceOptions, rng: np.random.Generator,
        truth: TruthFn,
    ) -> None:  # fmt: skip
        from nanoflie.sim.sensors.pal import PalCamera

        self.camera = PalCamera(world.model, vo.camera_name, vo.camera, rng)
        self._data = world.data
        self._world = world
        self._vehicle = vehicle
        self._truth = truth
        self._start_s = vo.start_s
        self._period = 1.0 / vo.camera.fps
        self._k = 0
        self._older: np.ndarray | None = None
        self._next_field_t = vo.start_s
        self._pending: list[CameraFrame] = []  # composed, not yet received
        self.counts = {"rendered": 0, "dropped_link": 0}
        self.render_ms: list[float] = []
        self.capture_truth: dict[int, Truth] = {}
        self.capture_truth_log: list[Truth] = []

    def intrinsics(self) -> Any:
        return self.camera.intrinsics()

    def next_event_t(self) -> float:
        t = self._next_field_t
        if self._pending:
            t = min(t, self._pending[0].t_receive)
        return t

    def poll(self, t: float) -> list[CameraFrame]:
        if t >= self._next_field_t - 1e-9:
            self._render(t)
        out = []
        while self._pending and self._pending[0].t_receive <= t + 1e-9:
            out.append(self._pending.pop(0))
        return out

    def _render(self, t: float) -> None:
        cam = self.camera
        w0 = time.perf_counter()
        self._world.sync()
        if self._older is None:
            self._older = cam.render_field(self._data, cam.options.older_parity)
            self._next_field_t = self._next_field_t + cam.options.field_dt
        else:
            newer = cam.render_field(self._data, 1 - cam.options.older_parity)
            v = self._vehicle
            frame = cam.compose(
                self._older,
                newer,
                t_capture=t,
                thrust_frac=v.thrust_fraction,
                vbat_v=v.battery.vbat,
                seq=self._k,
            )
            self.capture_truth[self._k] = self._truth()
            self.capture_truth_log.append(self.capture_truth[self._k])
            self._older = None
            self._k += 1
            self._next_field_t = self._start_s + self._k * self._period
            self.counts["rendered"] += 1
            if frame is None:
                self.counts["dropped_link"] += 1
            else:
                self._pending.append(frame)
                self._pending.sort(key=lambda f: f.t_receive)
        self.render_ms.append((time.perf_counter() - w0) * 1e3)

    def close(self) -> None:
        self.camera.close()


class SimGroundBaroStream:
    """The base-station barometer of the simulated vehicle (``baro.reference``).

    Polled with the time of a vehicle barometer reading, it returns the reference's reading
    current then (its latest conversion, which may repeat), as the host would read both.
    """

    name = "ground_baro"

    def __init__(self, reference: Any) -> None:
        self._reference = reference

    def next_event_t(self) -> float:
        return float("inf")

    def poll(self, t: float) -> list[Baro]:
        ref = self._reference(t)
        return [ref] if isinstance(ref, Baro) else []

    def close(self) -> None:
        pass


# ---------------------------------------------------------------------- builders
def sim_mocap_stream(ctx: FlightContext, ideal: bool = False) -> SimMocapStream:
    """``pose_source.mocap`` on the true pose (``ideal``: exact, unlagged, at 100 Hz)."""
    opts = ctx.scenario.pose_source.mocap
    if ideal:
        opts = replace(MocapOptions(), lag_s=0.0, noise_std_m=0.0, noise_yaw_deg=0.0)
    return SimMocapStream(opts, ctx.rngs.pose, ctx.truth, "truth" if ideal else "mocap")


def sim_ground_baro_stream(ctx: FlightContext) -> SimGroundBaroStream | None:
    """The simulated vehicle's reference barometer, or None when it has none."""
    baro = getattr(ctx.vehicle, "baro_source", None)
    ref = getattr(baro, "reference", None)
    return None if ref is None else SimGroundBaroStream(ref)


def build_sim_streams(ctx: FlightContext, kind: str) -> SourceStreams:
    """The simulated streams a pose source of ``kind`` reads."""
    ps = ctx.scenario.pose_source
    if kind in ("mocap", "truth"):
        return SourceStreams(mocap=sim_mocap_stream(ctx, ideal=kind == "truth"))
    if kind == "kinect":
        o = ps.kinect
        depth = SimDepthStream(ctx.world, o, ctx.rngs.kinect)
        mocap = sim_mocap_stream(ctx) if o.control == "truth" else None
        return SourceStreams(mocap=mocap, depth=depth)
    if kind == "vislam":
        vo = ps.vislam
        frames = SimPalStream(ctx.world, ctx.vehicle, vo, ctx.rngs.camera, ctx.truth)
        needs_mocap = vo.control_from == "mocap" or vo.bootstrap == "mocap"
        mocap = sim_mocap_stream(ctx) if needs_mocap else None
        baro = sim_ground_baro_stream(ctx) if vo.reference_baro else None
        return SourceStreams(mocap=mocap, frames=frames, ground_baro=baro)
    raise ScenarioError(
        f"no simulated sensor streams for pose source {kind!r}; allowed: mocap, truth, "
        "kinect, vislam",
        key="pose_source.kind",
    )


def sim_streams(ctx: FlightContext, kind: str) -> SourceStreams:
    """The simulated streams a source of ``kind`` reads, built from ``ctx.world``."""
    if ctx.world is None:
        raise ScenarioError(
            f"the {kind!r} pose source has no sensor streams: without a simulated world, "
            "pass the hardware streams (SourceStreams)",
            key="pose_source.kind",
        )
    return build_sim_streams(ctx, kind)
