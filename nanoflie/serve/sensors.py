"""The sensor streams of ``nanoflie serve``: the PAL camera, the Kinect and the ground barometer.

:class:`ServeSensors` renders what the scenario's pose source needs and streams it on the ports
of :func:`nanoflie.wire.side_streams.side_ports` (formats there):

- ``pose_source.kind: vislam``: the onboard PAL camera (``pose_source.vislam.camera``: its frame
  rate, fields, artefacts and capture lag) as HTTP video (``video_url``: lossless
  ``/video.pgm``, or ``/video.mjpg``), and the ground reference barometer over UDP;
- ``kinect``: the Kinect depth (``pose_source.kinect``: rate, lag, noise, resolution) over TCP,
  with the scenario's clutter moving along its tracks. The world must hold the Kinect camera
  (``KinectFlightSource.prepare_mjcf`` before the compile).

Timing: serve's loop calls :meth:`ServeSensors.tick` under its lock at every step, and stops
the physics at :meth:`next_event_t`. At a field's (or depth frame's) capture time the loop only
copies the simulation state into a snapshot (``mj_copyData``, microseconds); a render thread,
which owns the GL contexts (an EGL context is current on one thread only), renders the
snapshots, so rendering never stalls the physics. A frame is published when the sim clock
reaches its ``t_receive`` (capture time plus the drawn lag), or as soon as it is rendered if
that is later (counted as ``late``). When the render thread still has a frame waiting at the
next capture time the new frame is dropped (``dropped_busy``, summed in
``ServeStats.frames_dropped``); the render cost is in ``render_ms``.

Render budget: a PAL field costs about a SLAM frame, and serve shares the CPU with the flight.
With ``older_field: auto`` (the default), when the scenario's SLAM rebuilds the older field from
the newer one (``slam.preprocess.deinterlace``), a frame is rendered once, at its capture time;
``render`` renders the older field at its own time, 20 ms earlier. ``lag_ms``: capture to
publication, the drawn lag or, when later, the render's end (what a reader's lag then is).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import ScenarioError
from nanoflie.scenario.kinect_source import kinect_rig_options
from nanoflie.serve.publishers import TcpFramePublisher, UdpPublisher, VideoHttpServer
from nanoflie.wire.side_streams import (
    DEPTH_FLOAT32_M,
    DEPTH_UINT16_MM,
    encode_depth_frame,
    encode_ground_baro,
)

logger = logging.getLogger(__name__)

KINECT_CAMERA = "kinect"  # as nanoflie.pose_sources.kinect.CAMERA


@dataclass(frozen=True)
class SensorServeOptions:
    jpeg_quality: int = bounded(95, 50, 100, "the /video.mjpg stream")
    depth_dtype: Literal["uint16_mm", "float32_m"] = "uint16_mm"  # uint16: as the Kinect gives
    ground_baro_hz: float = bounded(0.0, 0.0, 200.0, "0: vehicle.telemetry.baro_hz, else 50")
    snapshots: int = bounded(4, 2, 16, "state copies in flight between loop and renderer")
    late_s: float = bounded(0.005, 0.0, 1.0, "published this long after t_receive: late")
    ready_timeout_s: float = bounded(60.0, 1.0, 600.0, "building the renderers")
    older_field: Literal["auto", "render", "newer"] = "auto"  # see the module docstring


@dataclass(frozen=True)
class SensorStreamStats:
    rendered: dict[str, int] = field(default_factory=dict)  # frames rendered, per stream
    published: dict[str, int] = field(default_factory=dict)
    dropped_busy: int = 0  # frames not rendered: the render thread was still busy
    dropped_link: int = 0  # PAL frames lost by the simulated link (drop_prob)
    late: int = 0
    max_late_ms: float = 0.0
    render_ms: dict[str, dict[str, float]] = field(default_factory=dict)  # p50, p95, max
    # capture to publication, per stream (the drawn lag, or the render time when that is later)
    lag_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    render_errors: int = 0
    clients: dict[str, int] = field(default_factory=dict)


_AT_ONCE = object()  # the older field's place holder: rendered with the newer one


def _render_once(mode: str, vo: Any) -> bool:
    """Whether a PAL frame is rendered once (``older_field`` of :class:`SensorServeOptions`)."""
    if mode != "auto":
        return mode == "newer"
    pre = vo.slam.preprocess
    return pre.deinterlace != "none" and pre.older_field == vo.camera.older_field


def _percentiles(ms: list[float]) -> dict[str, float]:
    if not ms:
        return {}
    a = np.asarray(ms)
    return {"p50": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


class _Renderer(threading.Thread):
    """Owns the GL renderers; renders submitted snapshots; hands back the finished frames."""

    def __init__(self, build: Callable[[], dict[str, Any]]) -> None:
        super().__init__(name="ServeSensors-render", daemon=True)
        self._build = build
        self.jobs: queue.Queue[tuple | None] = queue.Queue(1)
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.sensors: dict[str, Any] = {}

    def run(self) -> None:
        try:
            self.sensors = self._build()
        except BaseException as exc:  # reported by ServeSensors.start
            self.error = exc
            self.ready.set()
            return
        self.ready.set()
        try:
            while True:
                job = self.jobs.get()
                if job is None:
                    return
                fn, args = job
                fn(self.sensors, *args)
        finally:
            for s in self.sensors.values():
                s.close()


class ServeSensors:
    """Renders and streams the scenario's sensors for ``nanoflie serve`` (module docstring)."""

    def __init__(
        self,
        scenario: Any,
        vehicle: Any,
        rngs: Any,
        host: str = "127.0.0.1",
        unix_of: Callable[[float], float] | None = None,
        options: SensorServeOptions | None = None,
    ) -> None:
        self.scenario, self.vehicle, self.host = scenario, vehicle, host
        self.options = o = options or SensorServeOptions()
        self._unix_of = unix_of or (lambda t: time.time())
        self._rngs = rngs
        kind = scenario.pose_source.kind
        self.kinds: tuple[str, ...] = {"vislam": ("video", "baro"), "kinect": ("depth",)}.get(
            kind, ()
        )
        model = vehicle.world.model
        self._model = model
        self._pool: list[Any] = []
        if "video" in self.kinds or "depth" in self.kinds:
            import mujoco

            self._pool = [mujoco.MjData(model) for _ in range(o.snapshots)]
        self._pool_lock = threading.Lock()
        # (t_receive, stream, payload, t_capture)
        self._ready: list[tuple[float, str, Any, float]] = []
        self._ready_lock = threading.Lock()
        self._render_ms: dict[str, list[float]] = {"video": [], "depth": []}
        self._lag_ms: dict[str, list[float]] = {"video": [], "depth": []}
        self._counts = {"dropped_busy": 0, "dropped_link": 0, "late": 0, "render_errors": 0}
        self._rendered = {"video": 0, "depth": 0}
        self._published = {"video": 0, "depth": 0, "baro": 0}
        self._max_late = 0.0
        self.video: VideoHttpServer | None = None
        self.depth: TcpFramePublisher | None = None
        self.baro: UdpPublisher | None = None
        self._renderer: _Renderer | None = None
        self._next_t = {k: math.inf for k in ("video", "depth", "baro")}
        self._pal_k = 0
        self._pal_older: Any = None  # the snapshot of the pending frame's older field
        self._depth_k = 0
        self._setup_schedule()

    # -- set-up ----------------------------------------------------------------------------
    def _setup_schedule(self) -> None:
        sc = self.scenario
        if "video" in self.kinds:
            self._pal = sc.pose_source.vislam.camera
            self._pal_once = _render_once(self.options.older_field, sc.pose_source.vislam)
            self._next_t["video"] = 0.0
        if "depth" in self.kinds:
            import mujoco

            if mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, KINECT_CAMERA) < 0:
                raise ScenarioError(
                    "the served world has no Kinect camera: build it with the pose source's "
                    "prepare_mjcf "
                    "(nanoflie.flight.assemble.scenario_world(sc, source_factory(kind)))",
                    key="pose_source.kind",
                )
            self._kinect = sc.pose_source.kinect
            self._next_t["depth"] = 0.0
            self._clutter = [
                int(
                    self._model.body_mocapid[
                        mujoco.mj_name2id(
                            self._model, mujoco.mjtObj.mjOBJ_BODY, f"kinect_clutter{i}"
                        )
                    ]
                )
                for i in range(len(self._kinect.clutter))
            ]
        if "baro" in self.kinds:
            src = getattr(self.vehicle, "baro_source", None)
            self._ref_baro = getattr(src, "reference", None)
            hz = self.options.ground_baro_hz or sc.vehicle.telemetry.baro_hz or 50.0
            self._baro_period = 1.0 / hz
            self._baro_seq = 0
            self._baro_last_t = -math.inf
            if self._ref_baro is not None:
                self._next_t["baro"] = 0.0

    def _build_renderers(self) -> dict[str, Any]:
        """Runs on the render thread: the GL contexts are made current there."""
        out: dict[str, Any] = {}
        if "video" in self.kinds:
            from nanoflie.sim.sensors.pal import PalCamera

            vo = self.scenario.pose_source.vislam
            out["video"] = PalCamera(self._model, self._own(vo.camera_name), vo.camera,
                                     self._rngs.camera)
        if "depth" in self.kinds:
            from nanoflie.sim.sensors.kinect import KinectRig

            rig = kinect_rig_options(self._kinect)
            out["depth"] = KinectRig(self._model, KINECT_CAMERA, rig, self._rngs.kinect)
        return out

    def _own(self, name: str) -> str:
        """A vehicle part's name (``cf/pal``) on this vehicle of a swarm (``cf1/pal``)."""
        prefix = getattr(getattr(self.vehicle, "world", None), "prefix", "cf/")
        return prefix + name[3:] if name.startswith("cf/") else name

    @property
    def enabled(self) -> bool:
        return bool(self.kinds)

    def start(self, ports: dict[str, int]) -> ServeSensors:
        """Bind the streams (``ports``: :func:`side_ports`) and build the renderers."""
        o = self.options
        try:
            if "video" in self.kinds:
                self.video = VideoHttpServer(
                    self.host, ports.get("video", 0), o.jpeg_quality
                ).start()
            if "depth" in self.kinds:
                self.depth = TcpFramePublisher("depth", self.host, ports.get("depth", 0)).start()
            if "baro" in self.kinds:
                self.baro = UdpPublisher("baro", self.host, ports.get("baro", 0)).start()
            if self._pool:
                self._renderer = _Renderer(self._build_renderers)
                self._renderer.start()
                if not self._renderer.ready.wait(o.ready_timeout_s):
                    raise ScenarioError(
                        f"the sensor renderers took longer than {o.ready_timeout_s:g} s to build"
                    )
                if self._renderer.error is not None:
                    raise self._renderer.error
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.jobs.put(None)
            self._renderer.join(5.0)
            self._renderer = None
        for server in (self.video, self.depth, self.baro):
            if server is not None:
                server.close()
        self.video = self.depth = self.baro = None

    # -- addresses -------------------------------------------------------------------------
    def addresses(self) -> dict[str, str]:
        """The streams, as URLs (``video``, ``video_mjpeg``) and ``host:port`` strings."""
        out: dict[str, str] = {}
        if self.video is not None:
            out["video"] = self.video.url("pgm")
            out["video_mjpeg"] = self.video.url("mjpeg")
        if self.depth is not None:
            host, port = self.depth.address
            out["depth"] = f"tcp://{host}:{port}"
        if self.baro is not None:
            host, port = self.baro.address
            out["baro"] = f"udp://{host}:{port}"
        return out

    # -- the loop's side -------------------------------------------------------------------
    def next_event_t(self) -> float:
        t = min(self._next_t.values())
        with self._ready_lock:
            if self._ready:
                t = min(t, self._ready[0][0])
        return t

    def tick(self, t: float) -> None:
        """At sim time ``t``, under serve's lock: snapshot due captures, publish arrivals."""
        if not self.kinds:
            return
        # serve's loop steps to the nearest physics step: an event within half a step is due
        eps = 0.5 * self.vehicle.dt + 1e-9
        if t >= self._next_t["video"] - eps:
            self._tick_pal(t)
        if t >= self._next_t["depth"] - eps:
            self._tick_depth(t)
        if self.baro is not None:
            self.baro.serve_requests()
            if t >= self._next_t["baro"] - eps:
                self._tick_baro(t)
        self._publish_arrived(t + eps)

    def _snapshot(self) -> Any:
        import mujoco

        with self._pool_lock:
            if not self._pool:
                return None
            snap = self._pool.pop()
        mujoco.mj_copyData(snap, self._model, self.vehicle.data)
        return snap

    def _give_back(self, *snaps: Any) -> None:
        with self._pool_lock:
            self._pool.extend(s for s in snaps if s is not None)

    def _submit(self, fn: Callable[..., None], *args: Any) -> bool:
        r = self._renderer
        if r is None:
            return False
        try:
            r.jobs.put_nowait((fn, args))
            return True
        except queue.Full:
            return False

    def _tick_pal(self, t: float) -> None:
        po = self._pal
        period = 1.0 / po.fps
        if self._pal_older is None:  # the older field: start a frame, if the renderer keeps up
            busy = self._renderer is None or self._renderer.jobs.full()
            snap = _AT_ONCE if self._pal_once else None if busy else self._snapshot()
            if snap is None:
                self._counts["dropped_busy"] += 1
                self._pal_k += 1
                self._next_t["video"] = self._pal_k * period
                return
            self._pal_older = snap
            self._next_t["video"] = self._pal_k * period + po.field_dt
            return
        newer = self._snapshot()
        older, self._pal_older = self._pal_older, None
        older = None if older is _AT_ONCE else older
        v = self.vehicle
        args = (older, newer, t, float(v.thrust_fraction), float(v.battery.vbat), self._pal_k)
        if newer is None or not self._submit(self._render_pal, *args):
            self._counts["dropped_busy"] += 1
            self._give_back(older, newer)
        self._pal_k += 1
        self._next_t["video"] = self._pal_k * period

    def _render_pal(
        self,
        sensors: dict[str, Any],
        older: Any,
        newer: Any,
        t: float,
        thrust: float,
        vbat: float,
        seq: int,
    ) -> None:
        cam = sensors["video"]
        w0 = time.perf_counter()
        try:
            if older is None:  # both fields from the newer one's instant
                a, b = cam.render_fields_at_once(newer)
            else:
                a = cam.render_field(older, cam.options.older_parity)
                b = cam.render_field(newer, 1 - cam.options.older_parity)
            frame = cam.compose(a, b, t_capture=t, thrust_frac=thrust, vbat_v=vbat, seq=seq)
        except Exception:  # one bad frame must not end the stream
            logger.exception("serve: PAL render failed")
            self._counts["render_errors"] += 1
            return
        finally:
            self._give_back(older, newer)
        self._render_ms["video"].append((time.perf_counter() - w0) * 1e3)
        self._rendered["video"] += 1
        if frame is None:
            self._counts["dropped_link"] += 1
            return
        self._add_ready(frame.t_receive, "video", frame.image, frame.t_capture)

    def _tick_depth(self, t: float) -> None:
        o = self._kinect
        from nanoflie.pose_sources.kinect_world import track_position

        data = self.vehicle.data
        for obj, mid in zip(o.clutter, self._clutter, strict=True):
            data.mocap_pos[mid] = track_position(obj.track, t)
        busy = self._renderer is None or self._renderer.jobs.full()
        snap = None if busy else self._snapshot()
        if snap is None or not self._submit(self._render_depth, snap, self._depth_k):
            self._counts["dropped_busy"] += 1
            self._give_back(snap)
        self._depth_k += 1
        self._next_t["depth"] = self._depth_k / o.rate_hz

    def _render_depth(self, sensors: dict[str, Any], snap: Any, seq: int) -> None:
        w0 = time.perf_counter()
        try:
            frame = sensors["depth"].render(snap)
            dtype = DEPTH_UINT16_MM if self.options.depth_dtype == "uint16_mm" else DEPTH_FLOAT32_M
            data = encode_depth_frame(
                seq, frame.t_capture, self._unix_of(frame.t_capture), frame.depth_m, dtype
            )
        except Exception:
            logger.exception("serve: Kinect render failed")
            self._counts["render_errors"] += 1
            return
        finally:
            self._give_back(snap)
        self._render_ms["depth"].append((time.perf_counter() - w0) * 1e3)
        self._rendered["depth"] += 1
        self._add_ready(frame.t_receive, "depth", data, frame.t_capture)

    def _add_ready(self, t_receive: float, stream: str, payload: Any, t_capture: float) -> None:
        with self._ready_lock:
            self._ready.append((t_receive, stream, payload, t_capture))
            self._ready.sort(key=lambda r: r[0])

    def _publish_arrived(self, t: float) -> None:
        with self._ready_lock:
            n = 0
            while n < len(self._ready) and self._ready[n][0] <= t:
                n += 1
            due, self._ready[:n] = self._ready[:n], []
        for t_rx, stream, payload, t_capture in due:
            self._lag_ms[stream].append((t - t_capture) * 1e3)
            late = t - t_rx
            if late > self.options.late_s:
                self._counts["late"] += 1
                self._max_late = max(self._max_late, late)
            if stream == "video" and self.video is not None:
                self.video.publish(payload)
            elif stream == "depth" and self.depth is not None:
                self.depth.publish(payload)
            self._published[stream] += 1

    def _tick_baro(self, t: float) -> None:
        self._next_t["baro"] = (math.floor(t / self._baro_period + 1e-6) + 1) * self._baro_period
        b = self._ref_baro(t)
        if b is None or b.t <= self._baro_last_t:
            return
        self._baro_last_t = b.t
        assert self.baro is not None
        self.baro.send(
            encode_ground_baro(
                self._baro_seq, b.t, self._unix_of(b.t), b.pressure_pa, b.temperature_c
            )
        )
        self._baro_seq += 1
        self._published["baro"] += 1

    # -- stats ---------------------------------------------------------------------------------
    @property
    def frames_dropped(self) -> int:
        return self._counts["dropped_busy"]

    def stats(self) -> SensorStreamStats:
        c = self._counts
        clients = {}
        if self.video is not None:
            clients["video"] = self.video.clients
        if self.depth is not None:
            clients["depth"] = self.depth.clients
        if self.baro is not None:
            clients["baro"] = len(self.baro.subscribers)
        return SensorStreamStats(
            rendered=dict(self._rendered),
            published=dict(self._published),
            dropped_busy=c["dropped_busy"],
            dropped_link=c["dropped_link"],
            late=c["late"],
            max_late_ms=self._max_late * 1e3,
            render_ms={k: _percentiles(v) for k, v in self._render_ms.items() if v},
            lag_ms={k: _percentiles(v) for k, v in self._lag_ms.items() if v},
            render_errors=c["render_errors"],
            clients=clients,
        )
