"""The Kinect tracker as a flight source (``pose_source.kind: kinect``).

:meth:`KinectFlightSource.prepare_mjcf` adds the Kinect camera, the optional paper marker on the
vehicle and the clutter objects to the world before it is compiled. During the flight the source
renders a depth frame every 1 / ``rate_hz`` s (:class:`~nanoflie.sim.sensors.kinect.KinectRig`),
and when the frame reaches the host ``lag_s`` later it runs :class:`KinectTracker` on it with
the onboard attitude that arrived through :meth:`feed_telemetry` (eq. 4.29). The pose named by
``control`` goes to the controller; with ``mode: both`` the other one is scored against the truth
in the same run (:meth:`diagnostics`).

Before the first detection (the vehicle stands on the floor, inside the background) the
controller gets the start pose, so the take-off ramp lifts the vehicle into view
(``takeoff_prior``). With ``control: filtered`` and ``output_hz`` > 0 the filter's prediction
(from the frames received so far) is also delivered between frames, at that rate.

Observers receive ``ctx.emit("kinect", t_capture, t_receive=, depth=, detections=, poses=,
overlay=)`` per processed frame (the overlay is drawn only when someone watches or saves).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from nanoflie.errors import ScenarioError
from nanoflie.estimation.kinect.overlay import draw_detections
from nanoflie.estimation.kinect.tracker import KinectTracker, KinectTrackerOptions
from nanoflie.geometry.kinect_intrinsics import KinectIntrinsics
from nanoflie.messages import Attitude, DepthFrame, ImuSample, PoseEstimate
from nanoflie.metrics import frame_time_stats
from nanoflie.sim.sensors.kinect import KinectRig, KinectRigOptions, add_kinect, kinect_mount
from nanoflie.sources.kinect_options import KinectSourceOptions

if TYPE_CHECKING:
    from nanoflie.scenario import Scenario
    from nanoflie.sources import FlightContext

CAMERA = "kinect"
CLUTTER_PREFIX = "kinect_clutter"
RANGE_BINS_M = (0.0, 0.8, 1.0, 2.0, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)  # 0.8: Kinect minimum


def scaled_intrinsics(opts: KinectSourceOptions) -> KinectIntrinsics:
    """Kinect v1 intrinsics at the rendered resolution (pixel centres kept consistent)."""
    base = opts.noise.intrinsics
    s = opts.downscale
    if s == 1:
        return base
    return replace(
        base,
        width=base.width // s,
        height=base.height // s,
        fx=base.fx / s,
        fy=base.fy / s,
        cx=(base.cx + 0.5) / s - 0.5,
        cy=(base.cy + 0.5) / s - 0.5,
    )


def track_position(track: tuple[tuple[float, float, float, float], ...], t: float) -> np.ndarray:
    """Linear interpolation of (t, x, y, z) waypoints, held outside their time span."""
    a = np.asarray(track, float).reshape(-1, 4)
    return np.array([np.interp(t, a[:, 0], a[:, i]) for i in (1, 2, 3)])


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


class KinectFlightSource:
    """Depth rendering, tracking and pose delivery on the sim clock (see module docstring)."""

    name = "kinect"

    @classmethod
    def prepare_mjcf(cls, scenario: Scenario, mjcf_root: Any) -> None:
        o = scenario.pose_source.kinect
        add_kinect(
            mjcf_root, o.mount, o.height_m, o.xy_m, name=CAMERA, intrinsics=scaled_intrinsics(o)
        )
        if o.marker.size_m > 0.0:
            base = mjcf_root.find("body", "cf/base")
            if base is None:
                raise ScenarioError(
                    "the vehicle model has no body 'cf/base' for the marker",
                    key="pose_source.kinect.marker",
                )
            h = 0.5 * o.marker.size_m
            base.add(
                "geom",
                name="kinect_marker",
                type="box",
                size=[h, h, h],
                pos=list(o.marker.offset_m),
                contype=0,
                conaffinity=0,
                mass=0.0,
                rgba=[0.95, 0.95, 0.92, 1.0],
            )
        for i, obj in enumerate(o.clutter):
            body = mjcf_root.worldbody.add(
                "body",
                name=f"{CLUTTER_PREFIX}{i}",
                mocap="true",
                pos=list(track_position(obj.track, 0.0)),
            )
            size = [obj.size_m[0]] if obj.shape == "sphere" else list(obj.size_m)
            body.add(
                "geom",
                type=obj.shape,
                size=size,
                contype=0,
                conaffinity=0,
                density=0.0,
                rgba=list(obj.rgba),
            )

    def __init__(self, ctx: FlightContext) -> None:
        import mujoco

        sc = ctx.scenario
        o: KinectSourceOptions = sc.pose_source.kinect
        self.opts = o
        self._ctx = ctx
        self._data = ctx.world.data
        k = scaled_intrinsics(o)
        s = o.downscale
        noise = replace(o.noise, intrinsics=k, window_px=max(1, (o.noise.window_px // s) | 1))
        rig_opts = KinectRigOptions(noise=noise, latency_s=o.lag_s, add_noise=o.add_noise)
        self.rig = KinectRig(ctx.world.model, CAMERA, rig_opts, ctx.rngs.kinect)
        # the world's gravity, removed from the accelerometer for filter.prediction: imu
        self.tracker = KinectTracker(tracker_options(o), -float(ctx.world.model.opt.gravity[2]))
        self.T_KtoW_true = kinect_mount(o.mount, o.height_m, o.xy_m).T_KtoW
        to = sc.mission.takeoff
        self._t_airborne = to.wait_calibration_s + to.ramp_s
        t_bg = self.tracker.opts.background.n_frames / o.rate_hz
        if o.control != "truth" and t_bg > to.wait_calibration_s + 1e-9:
            raise ScenarioError(
                f"the Kinect background takes {t_bg:.2f} s ({self.tracker.opts.background.n_frames}"
                f" frames at {o.rate_hz:g} Hz) but the take-off starts at "
                f"{to.wait_calibration_s:g} s: raise wait_calibration_s or lower "
                "pose_source.kinect.tracker.background.n_frames",
                key="mission.takeoff.wait_calibration_s",
            )
        self._mocap_ids = []
        for i in range(len(o.clutter)):
            bid = mujoco.mj_name2id(
                ctx.world.model, mujoco.mjtObj.mjOBJ_BODY, f"{CLUTTER_PREFIX}{i}"
            )
            self._mocap_ids.append(int(ctx.world.model.body_mocapid[bid]))
        self._mocap = None
        if o.control == "truth":
            from nanoflie.sources import MocapFlightSource

            self._mocap = MocapFlightSource(ctx)
        self._period = 1.0 / o.rate_hz
        upsample = o.output_hz > 0.0 and o.control == "filtered"
        self._output_period = 1.0 / o.output_hz if upsample else float("inf")
        self._next_output = self._output_period
        self._predicted_poses = 0
        self._next_capture = 0.0
        self._pending: deque[DepthFrame] = deque()
        self._detected = False
        _, p0, _ = ctx.truth()
        self._p_start = np.asarray(p0, float).copy()
        self._overlay_dir = Path(o.overlay.dir) if o.overlay.dir else None
        if self._overlay_dir is not None:
            self._overlay_dir.mkdir(parents=True, exist_ok=True)
        # records for diagnostics
        self._truth_t: list[float] = []
        self._truth_p: list[np.ndarray] = []
        self._frames: list[dict[str, Any]] = []
        self._poses: dict[str, list[PoseEstimate]] = {"kinect_raw": [], "kinect_filtered": []}
        self._tracker_ms: list[float] = []
        self._render_ms: list[float] = []
        self._bg_frames = 0
        self._size_rejected = 0
        self._gated_out = 0
        self._prior_poses = 0
        self._processed = 0
        self._saved_overlays = 0

    # ------------------------------------------------------------------ scheduling
    def next_event_t(self) -> float:
        t = min(self._next_capture, self._next_output)
        if self._pending:
            t = min(t, self._pending[0].t_receive)
        if self._mocap is not None:
            t = min(t, self._mocap.next_event_t())
        return t

    def advance(self, t: float) -> list[PoseEstimate]:
        _, p, _ = self._ctx.truth()
        if not self._truth_t or t > self._truth_t[-1]:
            self._truth_t.append(float(t))
            self._truth_p.append(np.asarray(p, float).copy())
        self._move_clutter(t)
        if t >= self._next_capture - 1e-9:
            t0 = time.perf_counter()
            self._pending.append(self.rig.render(self._data))
            self._render_ms.append(1e3 * (time.perf_counter() - t0))
            while self._next_capture <= t + 1e-9:
                self._next_capture += self._period
        out: list[PoseEstimate] = []
        while self._pending and t >= self._pending[0].t_receive - 1e-9:
            out.extend(self._process(self._pending.popleft(), t))
        if self._mocap is not None:
            out.extend(self._mocap.advance(t))
        if t >= self._next_output - 1e-9:
            while self._next_output <= t + 1e-9:
                self._next_output += self._output_period
            if not out:
                out.extend(self._predicted(t))
        return out

    def _predicted(self, t: float) -> list[PoseEstimate]:
        """The filter's pose at ``t + output_lead_s`` from the frames received by ``t``."""
        if not self._detected:
            return []
        t_out = t + self.tracker.opts.filter.output_lead_s
        f = self.tracker.filter
        if not f.valid_at(t_out):
            return []
        self._predicted_poses += 1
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

    def feed_telemetry(self, messages: list[object]) -> None:
        # attitudes first: an IMU sample is rotated by the attitude at its time
        for m in messages:
            if isinstance(m, Attitude):
                self.tracker.feed(m)
        if self.tracker.imu is not None:
            for m in messages:
                if isinstance(m, ImuSample):
                    self.tracker.feed(m)

    def _move_clutter(self, t: float) -> None:
        for obj, mid in zip(self.opts.clutter, self._mocap_ids, strict=True):
            self._data.mocap_pos[mid] = track_position(obj.track, t)

    # ------------------------------------------------------------------ per frame
    def _process(self, frame: DepthFrame, t: float) -> list[PoseEstimate]:
        o = self.opts
        t0 = time.perf_counter()
        poses = self.tracker.feed(frame)
        ms = 1e3 * (time.perf_counter() - t0)
        if not self.tracker.background.ready or not poses:
            self._bg_frames += 1
            return self._prior(t) if self._mocap is None else []
        self._processed += 1
        self._tracker_ms.append(ms)
        res = self.tracker.last_result
        assert res is not None
        self._size_rejected += len(res.rejected)
        f = self.tracker.filter
        updated = f.t_last_update is not None and f.t_last_update == frame.t_capture
        self._gated_out += len(res.detections) - int(updated)
        by_source = {p.source: p for p in poses}
        for src, p in by_source.items():
            self._poses[src].append(p)
        self._frames.append(
            {
                "t_capture": frame.t_capture,
                "t_receive": frame.t_receive,
                "chosen": None if res.chosen is None else self.tracker.to_world(res.chosen.p_K),
                "candidates": len(res.detections),
                "rejected": len(res.rejected),
                "filtered": by_source.get("kinect_filtered"),
                "track": self._track_position(frame.t_capture),
            }
        )
        self._emit(frame, res, poses)
        if self._mocap is not None:
            return []
        ctrl = by_source[f"kinect_{o.control}"]
        if ctrl.valid:
            self._detected = True
            return [ctrl]
        return self._prior(t)

    def _track_position(self, t_capture: float) -> np.ndarray | None:
        """The filter's estimate at the frame's capture time, without the output lead."""
        f = self.tracker.filter
        if self.opts.mode == "raw" or not f.valid_at(t_capture):
            return None
        return f.predict_position(t_capture)

    def _prior(self, t: float) -> list[PoseEstimate]:
        if self._detected or not self.opts.takeoff_prior or self._mocap is not None:
            return []
        self._prior_poses += 1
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

    def _emit(self, frame: DepthFrame, res: Any, poses: list[PoseEstimate]) -> None:
        o = self.opts
        save = self._overlay_dir is not None and (self._processed - 1) % o.overlay.every == 0
        if not (self._ctx.observers or save):
            return
        img = draw_detections(
            frame.depth_m, res.detections, res.chosen, res.foreground, res.rejected
        )
        if save:
            assert self._overlay_dir is not None
            cv2.imwrite(str(self._overlay_dir / f"kinect_{frame.seq:05d}.png"), img)
            self._saved_overlays += 1
        self._ctx.emit(
            "kinect",
            frame.t_capture,
            t_receive=frame.t_receive,
            depth=frame.depth_m,
            detections=res,
            poses=poses,
            overlay=img,
        )

    # ------------------------------------------------------------------ results
    def _truth_at(self, t: np.ndarray) -> np.ndarray:
        tt = np.asarray(self._truth_t)
        pp = np.asarray(self._truth_p).reshape(-1, 3)
        return np.stack([np.interp(t, tt, pp[:, i]) for i in range(3)], axis=-1)

    def _pose_errors(self, src: str) -> dict[str, Any]:
        poses = [p for p in self._poses[src] if p.valid and p.t >= self._t_airborne]
        n_all = len([p for p in self._poses[src] if p.t >= self._t_airborne])
        if not poses or len(self._truth_t) < 2:
            return {"poses": n_all, "valid": 0}
        t = np.array([p.t for p in poses])
        t_rx = np.array([p.t_receive for p in poses])
        p = np.array([q.p_BinW for q in poses])
        e = p - self._truth_at(t)
        e_rx = p - self._truth_at(t_rx)
        norm = np.linalg.norm(e, axis=1)
        out = {
            "poses": n_all,
            "valid": len(poses),
            "rmse_cm": _rmse_cm(e),
            "max_cm": float(100 * norm.max()),
            "rmse_at_arrival_cm": _rmse_cm(e_rx),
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
            f for f in self._frames if f["track"] is not None and f["t_capture"] >= self._t_airborne
        ]
        if not fr:
            return {"valid": 0}
        t = np.array([f["t_capture"] for f in fr])
        e = np.array([f["track"] for f in fr]) - self._truth_at(t)
        norm = np.linalg.norm(e, axis=1)
        return {
            "valid": len(fr),
            "rmse_cm": _rmse_cm(e),
            "max_cm": float(100 * norm.max()),
            "wrong": int((norm > self.opts.wrong_position_m).sum()),
        }

    def _detection_stats(self) -> dict[str, Any]:
        if not self._frames or len(self._truth_t) < 2:
            return {"frames": 0}
        tc = np.array([f["t_capture"] for f in self._frames])
        p_W = self._truth_at(tc)
        T_WtoK = np.linalg.inv(self.T_KtoW_true)
        p_K = p_W @ T_WtoK[:3, :3].T + T_WtoK[:3, 3]
        k = self.tracker.opts.detector.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v, z = k.project(p_K)
        in_image = (z > 0) & (u >= 0) & (u <= k.width - 1) & (v >= 0) & (v <= k.height - 1)
        B = self.tracker.background.background
        ui = np.clip(np.rint(u), 0, k.width - 1).astype(int)
        vi = np.clip(np.rint(v), 0, k.height - 1).astype(int)
        bg_gap = np.where(in_image, B[vi, ui] - z, 0.0)
        det_opts = self.tracker.opts.detector
        clear = bg_gap >= det_opts.delta_min_m + 0.05  # the vehicle stands out of the background
        in_range = in_image & (z >= k.min_range_m) & (z <= det_opts.max_depth_m)
        has = np.array([f["chosen"] is not None for f in self._frames])
        chosen = np.array(
            [f["chosen"] if f["chosen"] is not None else np.full(3, np.nan) for f in self._frames]
        )
        err = np.linalg.norm(chosen - p_W, axis=1)
        wrong = has & ~(err <= self.opts.wrong_position_m)
        visible = in_range & clear & (tc >= self._t_airborne)
        # the filter's pose from each frame, scored against the truth at its own time
        fp = [f["filtered"] for f in self._frames]
        f_valid = np.array([p is not None and p.valid for p in fp])
        f_err = np.full(len(fp), np.nan)
        if f_valid.any():
            idx = np.nonzero(f_valid)[0]
            f_t = np.array([fp[i].t for i in idx])
            f_p = np.array([fp[i].p_BinW for i in idx])
            f_err[idx] = np.linalg.norm(f_p - self._truth_at(f_t), axis=1)
        f_wrong = f_valid & ~(f_err <= self.opts.wrong_position_m)
        bins = []
        for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:], strict=True):
            sel = in_image & clear & (z >= lo) & (z < hi) & (tc >= self._t_airborne)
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
            "frames": len(self._frames),
            "visible_frames": int(visible.sum()),
            "detected_visible": int((has & visible & ~wrong).sum()),
            "rate": float((has & visible & ~wrong).sum() / visible.sum())
            if visible.any()
            else None,
            "wrong": int(wrong.sum()),
            "when_not_visible": int((has & ~visible & (tc >= self._t_airborne)).sum()),
            "filtered_wrong": int((f_wrong & (tc >= self._t_airborne)).sum()),
            "by_depth": bins,
        }

    def diagnostics(self) -> dict[str, Any]:
        o = self.opts
        out: dict[str, Any] = {
            "mode": o.mode,
            "control": o.control,
            "rate_hz": o.rate_hz,
            "lag_s": o.lag_s,
            "resolution": list(o.resolution),
            "background_frames": self._bg_frames,
            "prior_poses": self._prior_poses,
            "predicted_poses": self._predicted_poses,
            "detection": self._detection_stats(),
            "size_rejected": self._size_rejected,
            "filter_rejected": self._gated_out if o.mode != "raw" else None,
            "tracker_ms": frame_time_stats(self._tracker_ms) if self._tracker_ms else None,
            "render_ms": frame_time_stats(self._render_ms) if self._render_ms else None,
            "overlays_saved": self._saved_overlays,
        }
        if o.mode in ("raw", "both"):
            out["raw"] = self._pose_errors("kinect_raw")
        if o.mode in ("filtered", "both"):
            out["filtered"] = self._pose_errors("kinect_filtered")
        return out

    def close(self) -> None:
        self.rig.close()


def _rmse_cm(e: np.ndarray) -> dict[str, float]:
    r = np.sqrt(np.mean(e**2, axis=0))
    return {
        "x": float(100 * r[0]),
        "y": float(100 * r[1]),
        "z": float(100 * r[2]),
        "xyz": float(100 * np.sqrt(np.sum(r**2))),
    }
