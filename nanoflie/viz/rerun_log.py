"""Rerun logging of a flight, as a :class:`~nanoflie.pose_sources.context.FlightObserver`.

The timeline is ``sim_time`` (seconds of simulated time, or flight time in the loop with
hardware). The entity tree is stable, so that blueprints and scripts can rely on it:

=================================  ==========================================================
``world``                          right-handed, Z up (static)
``world/room``                     the room's interior as a box, ``/flight_space`` the free
                                   space, ``/pieces`` furniture and posters (static)
``world/vehicle``                  the ground-truth pose (Transform3D), ``/body`` a box
``world/trajectory/gt``            the ground-truth path, decimated to ``trajectory_hz``
``world/trajectory/estimate``      the pose-source path (mocap, Kinect, VI-SLAM)
``world/goal``                     the reference position, logged when it changes
``world/kinect/frustum``           the Kinect's pose and pinhole, when the world has one
``world/vislam/keyframes/<i>``     keyframe frusta, ``world/vislam/landmarks`` points
``camera/pal/raw``                 the PAL frame as received
``camera/pal/preprocessed``        the frame the front end works on, with ``/features``,
                                   ``/matches`` and ``/inliers``
``kinect/depth``                   the depth image (m), with ``/detections`` (circles)
``kinect/overlay``                 the tracker's detection overlay
``pid/{x,y,z}/{p,i,d}``            the position controller's P, I and D contributions
``setpoint/{roll,pitch,yawrate,thrust}``   the commander stream
``thrust``, ``battery/vbat``       throttle fraction and battery voltage (100 Hz log)
``baro/altitude``                  barometric altitude (``Baro`` telemetry)
``slam/timing/<stage>``            per-stage VI-SLAM time, ms
=================================  ==========================================================

Sources hand their products over with ``ctx.emit(kind, t, **payload)``:

- ``"vislam"``: any of ``image``/``raw``/``frame`` (the PAL frame, an array or a
  CameraFrame), ``preprocessed``, ``features`` (N x 2 px, or an object with ``uv``),
  ``matches`` (M x 4 px: x0 y0 x1 y1, or M x 2 x 2), ``inliers`` (K x 2 px, or a boolean
  mask or index array into ``matches``), ``timing`` ({stage: ms}), ``keyframes`` (list of
  (p_CinW, q_WtoC_wxyz) or 4 x 4 T_CtoW), ``landmarks`` (L x 3 m) and ``camera`` (a dict
  with ``fx fy cx cy width height``, for the frusta);
- ``"kinect"``: ``depth`` (H x W float m, NaN invalid, or a DepthFrame), ``detections``
  (a DetectionResult, objects with ``u v radius_px`` and optionally ``accepted``, or N x 3
  u v r arrays) and ``overlay`` (an image, logged as ``kinect/overlay``).

Scalar series and the vehicle transform are buffered and sent as columns every ``flush_s``
of sim time; images are logged as they come (JPEG-compressed when ``jpeg_quality`` > 0).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.messages import Baro, ControllerTerms, PoseEstimate, Setpoint
from nanoflie.pose_sources.context import FlightContext, FlightObserver

logger = logging.getLogger(__name__)

TIMELINE = "sim_time"
BODY_HALF_M = (0.045, 0.045, 0.012)  # a box the size of a Crazyflie frame
KINECT_CAMERA = "kinect"


@dataclass(frozen=True)
class RerunOptions:
    application_id: str = "nanoflie"
    flush_s: float = bounded(1.0, 0.01, 60.0, "sim time between column sends")
    trajectory_hz: float = bounded(10.0, 0.1, 1000.0, "path decimation")
    image_every: int = bounded(1, 1, 1000, "log every n-th camera frame")
    depth_every: int = bounded(3, 1, 1000, "log every n-th depth frame")
    jpeg_quality: int = bounded(80, 0, 100, "0: raw images (large files)")
    image_plane_m: float = bounded(0.1, 0.01, 10.0, "frustum depth in the 3D view")


def rerun_observer(
    sc: Any,
    seed: int,
    path: str | Path | None = None,
    spawn: bool = False,
    options: RerunOptions | None = None,
) -> RerunObserver:
    """A flight observer that records to ``path`` (.rrd) and/or streams to a spawned viewer."""
    if path is None and not spawn:
        raise ValueError("rerun_observer needs a path, spawn=True, or both")
    return RerunObserver(sc, seed, path, spawn, options)


def _quat_xyzw(q_wxyz) -> list[float]:
    w, x, y, z = (float(v) for v in q_wxyz)
    return [x, y, z, w]


def _yaw_quat_xyzw(yaw_deg: float) -> list[float]:
    a = math.radians(yaw_deg) / 2.0
    return [0.0, 0.0, math.sin(a), math.cos(a)]


class _Series:
    """Buffered scalar series: path -> (times, values)."""

    def __init__(self) -> None:
        self.data: dict[str, tuple[list[float], list[float]]] = {}

    def add(self, path: str, t: float, value: float) -> None:
        ts, vs = self.data.setdefault(path, ([], []))
        ts.append(t)
        vs.append(float(value))

    def drain(self):
        out, self.data = self.data, {}
        return out.items()


class RerunObserver(FlightObserver):
    """Logs a flight to rerun under the entity tree in the module docstring."""

    def __init__(self, sc, seed: int, path=None, spawn: bool = False, options=None):
        self.sc, self.seed = sc, seed
        self.path = None if path is None else Path(path)
        self.spawn = spawn
        self.o = options or RerunOptions()
        self.rec = None
        self._series = _Series()
        self._vehicle: tuple[list[float], list[list[float]], list[list[float]]] = ([], [], [])
        self._gt: list[list[float]] = []
        self._est: list[list[float]] = []
        self._next_gt = 0.0
        self._next_est = 0.0
        self._next_flush = 0.0
        self._goal: np.ndarray | None = None
        self._t = 0.0
        self._frames = 0
        self._depths = 0
        self._camera: dict[str, float] | None = None
        self.counts: dict[str, int] = {}

    # -- life cycle ------------------------------------------------------------------------
    def start(self, ctx: FlightContext) -> None:
        import rerun as rr

        self.rr = rr
        rid = f"{self.sc.name}-{self.seed}"
        rec = rr.RecordingStream(self.o.application_id, recording_id=rid)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.spawn and self.path is not None:
            rec.spawn(connect=False)  # start the viewer, then stream to it and to the file
            rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink())
        elif self.spawn:
            rec.spawn()
        else:
            rec.save(str(self.path))
        self.rec = rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_room()
        rec.log(
            "world/vehicle/body",
            rr.Boxes3D(half_sizes=[BODY_HALF_M], colors=[(230, 90, 40)]),
            static=True,
        )
        self._log_kinect(ctx)

    def finish(self, result: Any) -> None:
        if self.rec is None:
            return
        self._flush(final=True)
        if result is not None and getattr(result, "failure", None):
            self.rec.log("events", self.rr.TextLog(str(result.failure), level="ERROR"))
        self.rec.flush()
        if self.path is not None:
            self.rec.disconnect()
        self.rec = None

    # -- static scene ----------------------------------------------------------------------
    def _log_room(self) -> None:
        from nanoflie.models.rooms import room_bounds, room_spec

        rr, rec = self.rr, self.rec
        name = self.sc.world.room
        try:
            spec = room_spec(name)
        except ValueError:
            return
        lx, ly, lz = spec.size_m
        rec.log(
            "world/room",
            rr.Boxes3D(
                centers=[[0.0, 0.0, lz / 2]],
                half_sizes=[[lx / 2, ly / 2, lz / 2]],
                colors=[(160, 160, 160)],
                labels=[name],
            ),
            static=True,
        )
        lo, hi = room_bounds(name)
        rec.log(
            "world/room/flight_space",
            rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=[(80, 160, 80)]),
            static=True,
        )
        if spec.pieces:
            rec.log(
                "world/room/pieces",
                rr.Boxes3D(
                    centers=[b.pos for b in spec.pieces],
                    half_sizes=[b.half for b in spec.pieces],
                    quaternions=[_yaw_quat_xyzw(b.yaw_deg) for b in spec.pieces],
                    labels=[b.name for b in spec.pieces],
                    fill_mode="solid",
                ),
                static=True,
            )

    def _log_kinect(self, ctx: FlightContext) -> None:
        world = getattr(ctx, "world", None)
        if world is None:
            return
        import mujoco

        cam = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_CAMERA, KINECT_CAMERA)
        if cam < 0:
            return
        from nanoflie.core.geometry.kinect_intrinsics import KinectIntrinsics

        mujoco.mj_forward(world.model, world.data)
        k = KinectIntrinsics()
        R_CamtoW = np.asarray(world.data.cam_xmat[cam]).reshape(3, 3)
        R_CVtoW = R_CamtoW @ np.diag([1.0, -1.0, -1.0])  # MuJoCo camera (-z view, y up) to OpenCV
        rr = self.rr
        self.rec.log(
            "world/kinect/frustum",
            rr.Transform3D(translation=np.asarray(world.data.cam_xpos[cam]), mat3x3=R_CVtoW),
            static=True,
        )
        self.rec.log(
            "world/kinect/frustum",
            rr.Pinhole(
                focal_length=[k.fx, k.fy],
                principal_point=[k.cx, k.cy],
                resolution=[k.width, k.height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=self.o.image_plane_m * 5,
            ),
            static=True,
        )
        self._count("world/kinect/frustum")

    # -- the flight ------------------------------------------------------------------------
    def on_tick(self, t: float, sample: dict[str, Any]) -> None:
        self._t = t
        p, q = sample["p_gt"], sample["q_gt"]
        ts, ps, qs = self._vehicle
        ts.append(t)
        ps.append([float(v) for v in p])
        qs.append(_quat_xyzw(q))
        if t >= self._next_gt - 1e-9:
            self._gt.append(ps[-1])
            self._next_gt = t + 1.0 / self.o.trajectory_hz
        s = self._series
        if sample.get("thrust_frac") is not None:
            s.add("thrust", t, sample["thrust_frac"])
        vbat = sample.get("vbat")
        if vbat is not None and math.isfinite(vbat):
            s.add("battery/vbat", t, vbat)
        g = np.asarray(sample["p_ref"], dtype=float)
        if self._goal is None or not np.array_equal(g, self._goal):
            self._goal = g.copy()
            self._set_time(t)
            self.rec.log("world/goal", self.rr.Points3D([g], radii=[0.03], colors=[(40, 200, 40)]))
            self._count("world/goal")
        if t >= self._next_flush:
            self._flush()
            self._next_flush = t + self.o.flush_s

    def on_pose(self, pose: PoseEstimate) -> None:
        t = pose.t_receive if pose.t_receive is not None else pose.t
        if pose.valid and t >= self._next_est - 1e-9 and np.all(np.isfinite(pose.p_BinW)):
            self._est.append([float(v) for v in pose.p_BinW])
            self._next_est = t + 1.0 / self.o.trajectory_hz

    def on_setpoint(self, setpoint: Setpoint) -> None:
        s, t = self._series, setpoint.t
        s.add("setpoint/roll", t, setpoint.roll_deg)
        s.add("setpoint/pitch", t, setpoint.pitch_deg)
        s.add("setpoint/yawrate", t, setpoint.yawrate_deg_s)
        s.add("setpoint/thrust", t, setpoint.thrust)

    def on_terms(self, terms: ControllerTerms) -> None:
        for kind in ("p", "i", "d"):
            for axis, value in getattr(terms, kind).items():
                self._series.add(f"pid/{axis}/{kind}", terms.t, value)

    def on_telemetry(self, message: object) -> None:
        if isinstance(message, Baro) and math.isfinite(message.asl_m):
            self._series.add("baro/altitude", message.t, message.asl_m)

    def on_event(self, kind: str, t: float, payload: dict[str, Any]) -> None:
        if self.rec is None:
            return
        if kind == "vislam":
            self._vislam(t, payload)
        elif kind == "kinect":
            self._kinect(t, payload)

    # -- sources' products -----------------------------------------------------------------
    def _vislam(self, t: float, pl: dict[str, Any]) -> None:
        rr = self.rr
        for stage, ms in (pl.get("timing") or {}).items():
            self._series.add(f"slam/timing/{stage}", t, ms)
        if isinstance(pl.get("camera"), dict):
            self._camera = pl["camera"]
        self._set_time(t)
        if "landmarks" in pl and pl["landmarks"] is not None:
            pts = np.asarray(pl["landmarks"], dtype=float).reshape(-1, 3)
            self.rec.log("world/vislam/landmarks", rr.Points3D(pts, radii=[0.01]))
            self._count("world/vislam/landmarks")
        for i, kf in enumerate(pl.get("keyframes") or ()):
            self._keyframe(i, kf)
        self._frames += 1
        if (self._frames - 1) % self.o.image_every:
            return
        raw = next((pl[k] for k in ("image", "raw", "frame") if pl.get(k) is not None), None)
        if raw is not None:
            self._image("camera/pal/raw", raw)
        pre = pl.get("preprocessed")
        base = "camera/pal/preprocessed"
        if pre is not None:
            self._image(base, pre)
        feats = pl.get("features")
        if feats is not None:
            f = _points2d(getattr(feats, "uv", feats))
            self.rec.log(f"{base}/features", rr.Points2D(f, radii=[1.5], colors=[(255, 200, 0)]))
            self._count(f"{base}/features")
        matches = pl.get("matches")
        m = None
        if matches is not None:
            m = np.asarray(matches, dtype=float).reshape(-1, 2, 2)
            self.rec.log(f"{base}/matches", rr.LineStrips2D(m, colors=[(0, 160, 255)]))
            self._count(f"{base}/matches")
        inl = pl.get("inliers")
        if inl is not None:
            pts = _inlier_points(inl, m)
            self.rec.log(f"{base}/inliers", rr.Points2D(pts, radii=[2.0], colors=[(0, 230, 0)]))
            self._count(f"{base}/inliers")

    def _keyframe(self, i: int, kf: Any) -> None:
        rr = self.rr
        if isinstance(kf, np.ndarray) and kf.shape == (4, 4):
            tr = rr.Transform3D(translation=kf[:3, 3], mat3x3=kf[:3, :3])
        else:
            p, q = kf
            tr = rr.Transform3D(translation=np.asarray(p, float), quaternion=_quat_xyzw(q))
        path = f"world/vislam/keyframes/{i}"
        self.rec.log(path, tr)
        cam = self._camera
        if cam is not None:
            self.rec.log(
                path,
                rr.Pinhole(
                    focal_length=[cam["fx"], cam["fy"]],
                    principal_point=[cam["cx"], cam["cy"]],
                    resolution=[cam["width"], cam["height"]],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=self.o.image_plane_m,
                ),
            )
        self._count("world/vislam/keyframes")

    def _kinect(self, t: float, pl: dict[str, Any]) -> None:
        rr = self.rr
        self._depths += 1
        if (self._depths - 1) % self.o.depth_every:
            return
        self._set_time(t)
        depth = pl.get("depth")
        if depth is not None:
            d = getattr(depth, "depth_m", depth)
            d = np.nan_to_num(np.asarray(d, dtype=np.float32), nan=0.0, posinf=0.0)
            mm = np.clip(d * 1000.0, 0, 65535).astype(np.uint16)  # REP 118 uint16 mm, 0 invalid
            self.rec.log("kinect/depth", rr.DepthImage(mm, meter=1000.0))
            self._count("kinect/depth")
        overlay = pl.get("overlay")
        if overlay is not None:
            self._image("kinect/overlay", overlay)
        dets = pl.get("detections")
        if dets is not None:
            uvr, ok = _detections(dets)
            colors = [(0, 230, 0) if a else (230, 40, 40) for a in ok]
            self.rec.log(
                "kinect/depth/detections",
                rr.Ellipses2D(
                    centers=uvr[:, :2], half_sizes=np.repeat(uvr[:, 2:3], 2, axis=1), colors=colors
                ),
            )
            self._count("kinect/depth/detections")

    # -- helpers ---------------------------------------------------------------------------
    def _image(self, path: str, image: Any) -> None:
        img = getattr(image, "image", image)
        img = np.asarray(img)
        if img.dtype != np.uint8:
            img = np.clip(img, 0, 255).astype(np.uint8)
        entity = self.rr.Image(img)
        if self.o.jpeg_quality > 0:
            entity = entity.compress(jpeg_quality=self.o.jpeg_quality)
        self.rec.log(path, entity)
        self._count(path)

    def _set_time(self, t: float) -> None:
        self.rec.set_time(TIMELINE, duration=float(t))

    def _count(self, path: str) -> None:
        self.counts[path] = self.counts.get(path, 0) + 1

    def _flush(self, final: bool = False) -> None:
        rr, rec = self.rr, self.rec
        ts, ps, qs = self._vehicle
        if ts:
            rec.send_columns(
                "world/vehicle",
                indexes=[rr.TimeColumn(TIMELINE, duration=ts)],
                columns=rr.Transform3D.columns(translation=ps, quaternion=qs),
            )
            self._count("world/vehicle")
            self._vehicle = ([], [], [])
        for path, (tv, vv) in self._series.drain():
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=tv)],
                columns=rr.Scalars.columns(scalars=vv),
            )
            self._count(path)
        self._set_time(self._t)
        for path, pts, color in (
            ("world/trajectory/gt", self._gt, (255, 255, 255)),
            ("world/trajectory/estimate", self._est, (255, 120, 0)),
        ):
            if len(pts) >= 2:
                rec.log(path, rr.LineStrips3D([pts], colors=[color], radii=[0.004]))
                self._count(path)


def _points2d(a: Any) -> np.ndarray:
    pts = getattr(a, "pt", None)
    if pts is not None:
        return np.asarray([pts])
    arr = np.asarray(a)
    if arr.dtype == object:  # cv2.KeyPoint list
        return np.asarray([k.pt for k in a], dtype=float).reshape(-1, 2)
    return arr.astype(float).reshape(-1, arr.shape[-1] if arr.ndim > 1 else 2)[:, :2]


def _inlier_points(inl: Any, matches: np.ndarray | None) -> np.ndarray:
    a = np.asarray(inl)
    if (
        matches is not None
        and a.ndim == 1
        and (a.dtype == bool or np.issubdtype(a.dtype, np.integer))
    ):
        return matches[a][:, 1, :]  # the current-frame end of each inlier match
    return a.astype(float).reshape(-1, 2)


def _detections(dets: Any) -> tuple[np.ndarray, list[bool]]:
    if hasattr(dets, "detections"):  # a DetectionResult: accepted and rejected components
        dets = [*dets.detections, *getattr(dets, "rejected", ())]
        if not dets:
            return np.zeros((0, 3)), []
    items = list(dets) if not isinstance(dets, np.ndarray) else None
    if items is not None and items and hasattr(items[0], "u"):
        uvr = np.array([[d.u, d.v, d.radius_px] for d in items], dtype=float)
        return uvr, [bool(getattr(d, "accepted", True)) for d in items]
    arr = np.asarray(dets, dtype=float).reshape(-1, 3)
    return arr, [True] * len(arr)
