"""The VI-SLAM as a flight source: renders the onboard PAL camera and runs the SLAM on it.

Schedule: frame k's older field is rendered at ``start_s + k / fps``, the newer one
``field_dt`` (20 ms) later, which is the frame's capture time; the frame reaches the host
after the drawn capture lag, the SLAM runs on it then, and its pose is handed to the
controller ``processing_latency_s`` later (a modelled figure, so runs repeat bit for bit; the
measured wall time is in the diagnostics).

Poses are in the world frame: the SLAM frame (gravity-aligned by the onboard attitude, origin
at the first keyframe) moved so that the first keyframe's body is where the vehicle was placed
at the start (the scenario's start pose, as it rests on the floor at t = 0), turned by
``world.start_yaw_deg`` minus the onboard yaw then (``anchor_to_start``); see
:mod:`nanoflie.estimation.vislam.manager`. The first keyframe must be taken before the vehicle
moves (``start_s`` before the take-off).

With ``control_from: mocap`` the controller gets motion-capture poses while the SLAM runs open
loop; its poses are scored against the true pose at each frame's capture time.

With ``predict.mode`` other than ``off`` the controller gets the SLAM's latest pose propagated
to the delivery time plus ``predict.lead_s`` (:mod:`nanoflie.estimation.vislam.predict`), with
each frame or at ``predict.output_hz``; the scored poses stay the SLAM's own.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from nanoflie.estimation.vislam.manager import VisualInertialSlam
from nanoflie.estimation.vislam.predict import PosePredictor, quat_to_R, truth_velocity
from nanoflie.messages import Baro, CameraFrame, ImuSample, PoseEstimate
from nanoflie.metrics import ate, scale_error_pct
from nanoflie.sources import FlightContext, MocapFlightSource
from nanoflie.trajectory import Trajectory

SCORE_FROM_S = 10.0  # prediction diagnostics: after the take-off and the SLAM's initialisation


def slam_options_for(ctx: FlightContext):
    """The SLAM options of the scenario, completed from the world and the vehicle."""
    sc = ctx.scenario
    vo = sc.pose_source.vislam
    so = vo.slam
    model = ctx.world.model
    cam_id = model.camera(vo.camera_name).id
    changes: dict[str, Any] = {"p_CinB": tuple(float(x) for x in model.cam_pos[cam_id])}
    if vo.anchor_to_start:  # where the vehicle is placed (held) before the flight starts
        _, p0, _ = ctx.truth()
        changes["anchor_p_BinW"] = tuple(float(x) for x in p0)
        changes["anchor_yaw_deg"] = float(sc.world.start_yaw_deg)
    if vo.baseline_from_takeoff:
        lift = sc.mission.takeoff.height_m - float(sc.world.start_p[2])
        changes["scale"] = dataclasses.replace(so.scale, baseline_m=max(lift, 0.05))
    return dataclasses.replace(so, **changes)


class VislamFlightSource:
    """Onboard camera -> VI-SLAM -> poses (or mocap poses, with the SLAM scored open loop)."""

    def __init__(self, ctx: FlightContext):
        from nanoflie.sim.sensors.pal import PalCamera

        self.ctx = ctx
        self.options = vo = ctx.scenario.pose_source.vislam
        self.camera = PalCamera(ctx.world.model, vo.camera_name, vo.camera, ctx.rngs.camera)
        self.slam_options = slam_options_for(ctx)
        self.slam = VisualInertialSlam(
            self.camera.intrinsics(), self.slam_options, ctx.rngs.estimator
        )
        self.mocap = (
            MocapFlightSource(ctx)
            if (vo.control_from == "mocap" or vo.bootstrap == "mocap")
            else None
        )
        self.name = "vislam" if vo.control_from == "vislam" else "mocap (vislam open loop)"
        co = vo.camera
        self._period = 1.0 / co.fps
        self._k = 0
        self._older: np.ndarray | None = None
        self._next_field_t = vo.start_s
        self._pending: list[CameraFrame] = []  # composed, not yet received
        # SLAM poses waiting for their latency: (delivery time, pose or None for "lost",
        # the SLAM's velocity in W, relocalised)
        self._out: list[tuple[float, PoseEstimate | None, np.ndarray | None, bool]] = []
        self._truth: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        self.slam_poses: list[PoseEstimate] = []
        self._truth_log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.truth_at_capture: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.counts = {
            "rendered": 0,
            "dropped_link": 0,
            "corrupt_true": 0,
            "corrupt_detected_true": 0,
            "corrupt_false_alarm": 0,
        }
        self.render_ms: list[float] = []
        self.slam_ms: list[float] = []
        baro = getattr(ctx.vehicle, "baro_source", None)
        self._ref_baro = getattr(baro, "reference", None) if vo.reference_baro else None
        self._ref_t = -np.inf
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
                gravity=-float(ctx.world.model.opt.gravity[2]),  # the world's, for the IMU
            )
        self._output_period = (
            1.0 / po.output_hz if self.predictor is not None and po.output_hz > 0 else np.inf
        )
        self._next_output = 0.0 if np.isfinite(self._output_period) else np.inf
        self._relocs = 0
        self._latest: PoseEstimate | None = None  # the newest SLAM pose delivered
        # (delivery, target time, prediction, SLAM position, its time, every method's)
        self._pred_log: list[tuple[float, float, np.ndarray, np.ndarray, float, dict]] = []
        self._vel_log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._truth_t: list[float] = []
        self._truth_p: list[np.ndarray] = []

    # --- schedule ---------------------------------------------------------------------------
    def next_event_t(self) -> float:
        t = self._next_field_t
        if self._pending:
            t = min(t, self._pending[0].t_receive)
        if self._out:
            t = min(t, self._out[0][0])
        t = min(t, self._next_output)
        if self.mocap is not None:
            t = min(t, self.mocap.next_event_t())
        return t

    def advance(self, t: float) -> list[PoseEstimate]:
        if t >= self._next_field_t - 1e-9:
            self._render(t)
        while self._pending and self._pending[0].t_receive <= t + 1e-9:
            self._process(self._pending.pop(0))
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
                self._latest = pe
                self._vel_log.append((pe.t, v, self.predictor.v.copy()))
                arrived = True
        due = t >= self._next_output - 1e-9
        while self._next_output <= t + 1e-9:
            self._next_output += self._output_period
        if self.predictor is not None:
            self._log_truth(t)
            if due or (arrived and not np.isfinite(self._output_period)):
                out.extend(self._predicted(t))
        mocap = self.mocap.advance(t) if self.mocap is not None else []
        if self.options.control_from == "mocap":
            return mocap
        if self.slam.state == "init" and self.options.bootstrap == "mocap":
            return mocap
        return out

    def _predicted(self, t: float) -> list[PoseEstimate]:
        """The latest SLAM pose propagated to ``t + lead_s``, from what was received by ``t``.

        The attitude is the SLAM's at capture (the controller uses only its yaw).
        """
        pe = self._latest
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
        self._pred_log.append((t, t_out, p, pe.p_BinW, pe.t, alt))
        return [PoseEstimate(t_out, p, pe.q_WtoB_wxyz, f"{self.slam.name}_predicted", True, t)]

    def _log_truth(self, t: float) -> None:
        if not self._truth_t or t > self._truth_t[-1] + 0.004:
            _, p, _ = self.ctx.truth()
            self._truth_t.append(float(t))
            self._truth_p.append(np.asarray(p, float).copy())

    def _render(self, t: float) -> None:
        cam = self.camera
        data = self.ctx.world.data
        w0 = time.perf_counter()
        if self._older is None:
            self._older = cam.render_field(data, cam.options.older_parity)
            self._next_field_t = self._next_field_t + cam.options.field_dt
        else:
            newer = cam.render_field(data, 1 - cam.options.older_parity)
            v = self.ctx.vehicle
            frame = cam.compose(
                self._older,
                newer,
                t_capture=t,
                thrust_frac=v.thrust_fraction,
                vbat_v=v.battery.vbat,
                seq=self._k,
            )
            self._truth[self._k] = self.ctx.truth()
            self._truth_log.append(self._truth[self._k])
            self._older = None
            self._k += 1
            self._next_field_t = self.options.start_s + self._k * self._period
            self.counts["rendered"] += 1
            if frame is None:
                self.counts["dropped_link"] += 1
            else:
                self._pending.append(frame)
                self._pending.sort(key=lambda f: f.t_receive)
        self.render_ms.append((time.perf_counter() - w0) * 1e3)

    def _process(self, frame: CameraFrame) -> None:
        w0 = time.perf_counter()
        before = self.slam.counts["corrupt"]
        poses = self.slam.feed_frame(frame)
        self.slam_ms.append((time.perf_counter() - w0) * 1e3)
        detected = self.slam.counts["corrupt"] > before
        self.counts["corrupt_true"] += frame.corrupt
        self.counts["corrupt_detected_true"] += frame.corrupt and detected
        self.counts["corrupt_false_alarm"] += detected and not frame.corrupt
        truth = self._truth.pop(frame.seq, None)
        t_ready = frame.t_receive + self.options.processing_latency_s
        v_W = self.slam.velocity_W
        restart = self.slam.counts["relocalisations"] != self._relocs
        self._relocs = self.slam.counts["relocalisations"]
        for p in poses:
            pe = PoseEstimate(p.t, p.p_BinW, p.q_WtoB_wxyz, p.source, p.valid, t_ready)
            if truth is not None:
                self.slam_poses.append(pe)
                self.truth_at_capture.append(truth)
            self._out.append((t_ready, pe, v_W.copy(), restart))
        if not poses and self.slam.state == "lost" and self.predictor is not None:
            self._out.append((t_ready, None, None, True))
        if self.predictor is not None:
            self.predictor.R_StoW = self.slam.R_StoW
        if self.ctx.observers:
            st = self.slam.stats[-1]
            self.ctx.emit(
                "vislam",
                frame.t_capture,
                frame=frame,
                state=st.state,
                features=self.slam.last_features,
                timing=dict(st.ms),
                pose=poses[0] if poses else None,
            )

    # --- telemetry --------------------------------------------------------------------------
    def feed_telemetry(self, messages: list[object]) -> None:
        self.slam.feed(messages)
        if self.predictor is not None:
            for msg in messages:
                if isinstance(msg, ImuSample):
                    q = self.slam.attitude.at(msg.t)
                    R = None if q is None else quat_to_R(q)
                    self.predictor.on_imu(msg.t, msg.acc_B_m_s2, R)
        if self._ref_baro is None:
            return
        for msg in messages:
            if isinstance(msg, Baro) and msg.t > self._ref_t:
                self._ref_t = msg.t
                ref = self._ref_baro(msg.t)
                if isinstance(ref, Baro):
                    self.slam.feed_baro(ref, reference=True)

    # --- results ----------------------------------------------------------------------------
    def scored_estimates(self) -> list[PoseEstimate]:
        """The SLAM's own poses (not the bootstrap or mocap poses the controller may get)."""
        return sorted(self.slam_poses, key=lambda p: p.t)

    def score(self) -> dict[str, Any]:
        """ATE of the SLAM poses against the truth at their capture times (cm)."""
        out: dict[str, Any] = {"poses": len(self.slam_poses)}
        n = min(len(self.slam_poses), len(self.truth_at_capture))
        if n < 3:
            return out
        order = np.argsort([p.t for p in self.slam_poses[:n]], kind="stable")
        poses = [self.slam_poses[i] for i in order]
        truth = [self.truth_at_capture[i] for i in order]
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
        out["first_baseline"] = self._first_baseline()
        return out

    def _first_baseline(self) -> dict[str, Any] | None:
        """The first two keyframes' baseline: the SLAM's against the true one (m)."""
        kfs = [self.slam.map.keyframes.get(i) for i in (0, 1)]
        if None in kfs or not self._truth_log:
            return None
        t_log = np.array([tr[0] for tr in self._truth_log])
        p_true = [self._truth_log[int(np.argmin(np.abs(t_log - kf.t)))][1] for kf in kfs]
        true = p_true[1] - p_true[0]
        est = kfs[1].p_CinS - kfs[0].p_CinS
        w = self.slam_options.scale.baro_window_s
        z_log = np.array([tr[1][2] for tr in self._truth_log])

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

    def diagnostics(self) -> dict[str, Any]:
        d: dict[str, Any] = {"slam": self.slam.summary(), "camera": dict(self.counts)}
        d["score"] = self.score()
        if self.slam_ms:
            a = np.array(self.slam_ms)
            d["slam_wall_ms"] = {
                "p50": float(np.median(a)),
                "p95": float(np.percentile(a, 95)),
                "max": float(a.max()),
            }
        if self.render_ms:
            d["render_field_ms_mean"] = float(np.mean(self.render_ms))
        d["scale_method"] = self.slam_options.scale.method
        if self.predictor is not None:
            d["prediction"] = self._prediction_stats()
        return d

    def _prediction_stats(self) -> dict[str, Any]:
        """The predictions against the truth at their target times, and the velocities.

        ``pred_rmse_cm``: predicted position - true position at ``t + lead_s``; ``stale_rmse_cm``:
        the SLAM pose it came from against the same truth (what no prediction would give);
        velocities (m/s) against the truth at the capture time. From ``SCORE_FROM_S`` on.
        """
        assert self.predictor is not None
        out: dict[str, Any] = {
            "predicted": len(self._pred_log),
            "filter_starts": self.predictor.filter.starts,
            "filter_rebases": self.predictor.filter.rebases,
        }
        if len(self._truth_t) < 3:
            return out
        tt, pp = np.asarray(self._truth_t), np.asarray(self._truth_p)
        rows = [r for r in self._pred_log if SCORE_FROM_S <= r[1] <= tt[-1]]
        if rows:
            tq = np.array([r[1] for r in rows])
            gt = np.stack([np.interp(tq, tt, pp[:, i]) for i in range(3)], axis=-1)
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
        arr = [
            (p, tr[0])
            for p, tr in zip(self.slam_poses, self.truth_at_capture, strict=False)
            if p.t >= SCORE_FROM_S and p.t_receive is not None
        ]
        if arr:
            # the SLAM's capture time (timestamp filter) to delivery; its error against the truth
            out["capture_to_arrival_s"] = float(np.mean([p.t_receive - p.t for p, _ in arr]))
            dt = np.array([p.t - t_true for p, t_true in arr])
            out["capture_time_error_ms"] = [float(1e3 * dt.mean()), float(1e3 * dt.std())]
        vel = [r for r in self._vel_log if SCORE_FROM_S <= r[0] <= tt[-1]]
        if vel:
            v_true = truth_velocity(tt, pp)(np.array([r[0] for r in vel]))
            for k, name in ((1, "slam"), (2, "used")):
                e = np.array([r[k] for r in vel]) - v_true
                out[f"v_{name}_rmse_m_s"] = [float(x) for x in np.sqrt(np.mean(e**2, axis=0))]
            out["v_true_rms_m_s"] = [float(x) for x in np.sqrt(np.mean(v_true**2, axis=0))]
        return out

    def close(self) -> None:
        self.slam.close()
        self.camera.close()
