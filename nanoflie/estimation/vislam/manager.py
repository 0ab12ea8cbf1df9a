"""The VI-SLAM manager: orchestrates the stages, owns no algorithm (cf. open_vins' VioManager).

``feed_attitude`` / ``feed_imu`` / ``feed_baro`` fill the buffers; ``feed_frame`` runs one
frame through preprocessing, the front end, initialisation or tracking, keyframe insertion
and the bundle-adjustment hand-off, and returns the pose (none for a rejected frame or while
initialising or lost).

Frames. S, the SLAM frame, is the frame of the onboard attitude estimate (gravity aligned,
z up, the onboard yaw), metric after the scale initialisation, with its origin at the first
keyframe's camera. The output world frame W is S shifted so that the body at the first
keyframe sits at ``anchor_p_BinW`` and turned about z by ``anchor_yaw_deg`` minus the onboard
yaw then (the start pose the vehicle is held at); without an anchor, W = S moved to the first
keyframe's body.

Rotation (``rotation``). ``prior``: each frame's rotation comes from the onboard attitude
(the thesis); tracking refines it, the next frame takes the prior again. ``gyro`` (a raw IMU):
each frame's rotation is the last tracked rotation turned by the de-biased gyro
(vislam/gyro_attitude.py), so the images correct the attitude; the first map's relative
rotation is the images' (five-point), the gyro bias is fitted to the tracked rotations and the
gravity direction comes from the visual-inertial alignment, which then turns S to be gravity
aligned (vislam/motion_start.py).

Recovery: after ``track.new_map_after_lost`` lost frames in a row a new map is started and
initialised as the first one, with a scale method that works from any motion (``imu``,
``scene_depth``; the barometer's needs the start procedure's lift); each stretch tracked
between losses is a segment (vislam/segments.py).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from nanoflie.core.geometry.camera_models import Camera
from nanoflie.core.geometry.rotation import R_to_quat, quat_to_R, yaw_from_R
from nanoflie.core.messages import Attitude, Baro, CameraFrame, ImuSample, PoseEstimate
from nanoflie.estimation.vislam.alignment import AttitudeBuffer, BaroBuffer, map_scale
from nanoflie.estimation.vislam.features import FeatureExtractor, camera_roll_deg
from nanoflie.estimation.vislam.first_map import add_first_map, refine_first_map
from nanoflie.estimation.vislam.gyro_attitude import GyroAttitude
from nanoflie.estimation.vislam.imu_scale import (
    first_map_parallax_deg,
)
from nanoflie.estimation.vislam.inertial import ImuBuffer
from nanoflie.estimation.vislam.map import SlamMap
from nanoflie.estimation.vislam.optimiser import BundleAdjuster, build_problem, merge
from nanoflie.estimation.vislam.options import (
    SlamOptions,
)
from nanoflie.estimation.vislam.preprocess import Preprocessor
from nanoflie.estimation.vislam.scale_steps import ScaleSteps
from nanoflie.estimation.vislam.segments import SegmentLog
from nanoflie.estimation.vislam.status import MAX_LOST_S, estimator_status
from nanoflie.estimation.vislam.summary import slam_summary
from nanoflie.estimation.vislam.tracker import (
    Frame,
    Initialiser,
    TrackResult,
    focal_px,
    keyframe_disparity_deg,
    new_landmarks,
    track,
)

# camera C (x right, y down, z forward) on a forward-looking body B (x forward, y left, z up)




@dataclass
class FrameStats:
    """One frame's counts and per-stage times (ms)."""

    t: float
    state: str
    features: int = 0
    matches: int = 0
    inliers: int = 0
    compared: int = 0
    possible: int = 0
    keyframe: bool = False
    ms: dict[str, float] = field(default_factory=dict)


def Rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class VisualInertialSlam(ScaleSteps):
    """Monocular keyframe VI-SLAM with an IMU rotation prior and barometric scale."""

    def __init__(self, camera: Camera, options: SlamOptions | None = None,
                 rng: np.random.Generator | None = None, name: str = "vislam"):
        if rng is None:
            raise ValueError("VisualInertialSlam needs an explicit numpy.random.Generator")
        self.options = o = options or SlamOptions()
        self.camera = camera
        self.name = name
        self.rng = rng
        self.focal = focal_px(camera)
        self.R_CtoB = np.asarray(o.R_CtoB, float)
        self.p_CinB = np.asarray(o.p_CinB, float)
        self.preprocess = Preprocessor(o.preprocess)
        self.frontend = FeatureExtractor(camera, o.features)
        self.map = SlamMap(o.map)
        self.ba = BundleAdjuster(o.optimiser)
        self.attitude = AttitudeBuffer()
        self.baro = BaroBuffer()
        self.imu = ImuBuffer()  # the raw IMU: the parallax gate and the IMU scale
        self.gyro_bias_rad_s = np.zeros(3)  # removed from the gyro (a dataset's standstill)
        self.gyro = GyroAttitude(self.imu) if o.rotation == "gyro" else None
        self.inertial = self._new_inertial()
        self.initialiser = Initialiser(o.init, self.focal, rng,
                                       vision_rotation=o.rotation == "gyro")
        self.segments = SegmentLog()
        self._held: list[tuple[float, np.ndarray, np.ndarray]] = []  # poses before the scale
        self._lost_run = 0
        self._map_index = 0
        self._t_lost = 0.0
        self._prev_frame_t = -math.inf
        self._last_pose: PoseEstimate | None = None
        self.state = "init"
        self.stats: list[FrameStats] = []
        self.counts = {"frames": 0, "corrupt": 0, "no_attitude": 0, "lost_frames": 0,
                       "relocalisations": 0, "keyframes": 0, "imu": 0, "init_attempts": 0,
                       "out_of_order": 0}
        self.scale = None
        self.last_features = None
        # (t_ref, t_cur) -> whether the IMU saw motion between them; None: no gate. A first
        # map from two frames without motion between them is refused ("no_motion").
        self.motion_gate = None
        self.no_motion = 0
        self.low_parallax = 0  # first maps refused by the gyro parallax gate
        self.init_gyro_parallax_deg: float | None = None
        self._offsets: deque[float] = deque()
        self._last_frame_t = -math.inf
        self._last_R: np.ndarray | None = None
        self._last_p: np.ndarray | None = None
        self._last_t = 0.0
        self._v = np.zeros(3)
        self._last_kf_t = -math.inf
        self._R_StoW = np.eye(3)
        self._p_offset = np.zeros(3)  # p_W = R_StoW p_BinS + offset

    # --- buffers ----------------------------------------------------------------------------
    @property
    def R_StoW(self) -> np.ndarray:
        """Rotation from the SLAM frame S to the world frame W of its poses."""
        return self._R_StoW

    @property
    def velocity_W(self) -> np.ndarray:
        """The tracker's velocity estimate (frame-to-frame differences, smoothed), in W."""
        return self._R_StoW @ self._v

    def feed_attitude(self, msg: Attitude) -> None:
        self.attitude.add(msg.t, msg.q_WtoB_wxyz)

    def feed_imu(self, msg: ImuSample) -> None:
        self.counts["imu"] += 1
        self.imu.add(msg.t, msg.gyro_B_rad_s, msg.acc_B_m_s2)

    def feed_baro(self, msg: Baro, reference: bool = False) -> None:
        self.baro.add(msg.t, msg.asl_m, reference)

    def feed(self, messages: Iterable[object]) -> None:
        for msg in messages:
            if isinstance(msg, Attitude):
                self.feed_attitude(msg)
            elif isinstance(msg, ImuSample):
                self.feed_imu(msg)
            elif isinstance(msg, Baro):
                self.feed_baro(msg)

    # --- frames -----------------------------------------------------------------------------
    def frame_time(self, frame: CameraFrame) -> float:
        """Capture-time estimate of a frame.

        The camera runs on its own clock at ``frame_period_s``; the lag to the host varies
        (21 +/- 11 ms). The filter fits ``t_receive = seq * period + offset + lag`` over the
        last ``timestamp_window`` frames and returns ``seq * period + offset``, which removes
        the lag's jitter; without it, ``t_receive - capture_lag_s``.
        """
        o = self.options
        if o.use_frame_capture_time:
            return frame.t_capture
        if o.frame_period_s <= 0:
            return frame.t_receive - o.capture_lag_s
        nominal = frame.seq * o.frame_period_s
        self._offsets.append(frame.t_receive - nominal)
        if len(self._offsets) > o.timestamp_window:
            self._offsets.popleft()
        return nominal + float(np.mean(self._offsets)) - o.capture_lag_s

    def feed_frame(self, frame: CameraFrame) -> list[PoseEstimate]:
        t = self.frame_time(frame)
        st = FrameStats(t, self.state)
        self.stats.append(st)
        self.counts["frames"] += 1
        if t <= self._last_frame_t:  # overtaken by a later frame on the link: too old now
            self.counts["out_of_order"] += 1
            st.state = "out_of_order"
            return []
        self._prev_frame_t, self._last_frame_t = self._last_frame_t, t
        t0 = time.perf_counter()
        cpu0 = time.thread_time()
        result = self.ba.poll()
        if result is not None:
            merge(self.map, result, self.options.map.cull_max_error_deg)
        t1 = time.perf_counter()
        pre = self.preprocess(frame.image, frame.interlaced)
        t2 = time.perf_counter()
        st.ms.update(merge=(t1 - t0) * 1e3, preprocess=(t2 - t1) * 1e3)
        if pre.corrupt:
            self.counts["corrupt"] += 1
            st.state = "corrupt"
            st.ms["total"] = (t2 - t0) * 1e3
            return []
        R_BtoS = self._rotation_prior(t)
        if R_BtoS is None:
            self.counts["no_attitude"] += 1
            st.state = "no_attitude"
            return []
        R_CtoS = R_BtoS @ self.R_CtoB
        feats = self.frontend.extract(pre.image, self.preprocess.mask, camera_roll_deg(R_CtoS))
        t3 = time.perf_counter()
        st.features = len(feats)
        self.last_features = feats
        st.ms["features"] = (t3 - t2) * 1e3
        fr = Frame(t, R_CtoS, feats, feats.f_C @ R_CtoS.T)
        if self.state == "init":
            out = self._initialise(fr, st)
        else:
            out = self._track(fr, st)
        self.segments.poses([p.t for p in out])
        if out:
            self._last_pose = out[-1]
        st.ms["total"] = (time.perf_counter() - t0) * 1e3
        st.ms["cpu"] = (time.thread_time() - cpu0) * 1e3
        return out

    def _rotation_prior(self, t: float) -> np.ndarray | None:
        """R_BtoS of a frame: the onboard attitude, or the gyro chained (module docstring)."""
        if self.gyro is None:
            q = self.attitude.at(t)
            return None if q is None else quat_to_R(q)
        if not self.gyro.seated:  # before any map: the onboard attitude, else the tilt
            q = self.attitude.at(t)
            R0 = quat_to_R(q) if q is not None else self.gyro.tilt_at(t)
            if R0 is None:
                return None
            self.gyro.bias = self.gyro_bias_rad_s
            self.gyro.seat(t, R0)
        R = self.gyro.at(t)
        if R is not None and t > self.gyro.t_ref:  # chained frame to frame (the tracker
            self.gyro.seat(t, R)  # re-seats it on its own rotation)
        return R

    def _initialise(self, fr: Frame, st: FrameStats) -> list[PoseEstimate]:
        t0 = time.perf_counter()
        res = self.initialiser.step(fr)
        st.matches = self.initialiser.tracked
        self.counts["init_attempts"] = self.initialiser.attempts
        st.ms["init"] = (time.perf_counter() - t0) * 1e3
        if res is None:
            return []
        if self.motion_gate is not None and not self.motion_gate(res.ref.t, res.cur.t):
            self.no_motion += 1
            st.state = "no_motion"
            return []
        if not self._parallax_ok(res):
            self.low_parallax += 1
            st.state = "low_parallax"
            return []
        o = self.options
        dz = None
        a0 = self.baro.altitude(res.ref.t, o.scale.baro_window_s)
        a1 = self.baro.altitude(res.cur.t, o.scale.baro_window_s)
        if a0 is not None and a1 is not None:
            dz = a1 - a0
        depths = np.linalg.norm(res.points_ref_C, axis=1)
        self.scale = map_scale(o.scale, res.t_unit_S, depths, dz)
        c0 = np.zeros(3)
        kf0, kf1, n_points = add_first_map(self.map, res, self.scale.scale)
        self.counts["keyframes"] += 2
        c1, scale = refine_first_map(self.map, kf0, kf1, o, dz)
        self.scale = scale or self.scale
        self._anchor(res.ref.R_CtoS, c0)
        self._submit_ba()
        self.state = "tracking"
        self.segments.start(res.ref.t, self._map_index,
                            "new map" if self._map_index else "first map")
        R1 = self.map.keyframes[kf1.id].R_CtoS
        self._set_pose(fr.t, R1, c1, reset_velocity=True)
        self._last_kf_t = fr.t
        st.state, st.inliers, st.keyframe = "initialised", n_points, True
        if self.inertial is not None:
            self.inertial.gyro_bias = (self.gyro.bias if self.gyro is not None
                                       else self.gyro_bias_rad_s)
            self.inertial.start(res.ref.t, res.ref.R_CtoS @ self.R_CtoB.T, c0, fr.t,
                                R1 @ self.R_CtoB.T, c1)
            if o.scale.imu_hold_poses:
                st.state = "scale_pending"
                self._held = [(fr.t, R1, c1.copy())]
                return []
        return [self._pose_estimate(fr.t, R1, c1)]

    def _parallax_ok(self, res) -> bool:
        """The first map's parallax after de-rotating by the gyro (none without the raw IMU),
        or, with ``rotation: gyro``, by the images' own rotation."""
        need = self.options.init.min_gyro_parallax_deg
        if self.gyro is not None:
            par = res.vision_parallax_deg
        else:
            par = first_map_parallax_deg(self.imu, res, self.gyro_bias_rad_s, self.R_CtoB)
        self.init_gyro_parallax_deg = par if par is not None else self.init_gyro_parallax_deg
        return need <= 0 or par is None or par >= need

    def _anchor(self, R_CtoS0: np.ndarray, c0: np.ndarray) -> None:
        o = self.options
        R_BtoS0 = R_CtoS0 @ self.R_CtoB.T
        p_B0inS = c0 - R_BtoS0 @ self.p_CinB
        yaw_deg, p_anchor = o.anchor_yaw_deg, o.anchor_p_BinW
        if self._map_index and self._last_pose is not None:  # a new map: where it was
            p_anchor = self._last_pose.p_BinW
            yaw_deg = math.degrees(yaw_from_R(quat_to_R(self._last_pose.q_WtoB_wxyz)))
        yaw = 0.0 if yaw_deg is None else math.radians(yaw_deg) - yaw_from_R(R_BtoS0)
        self._R_StoW = Rz(yaw)
        p_anchor = np.zeros(3) if p_anchor is None else np.asarray(p_anchor, float)
        self._p_offset = p_anchor - self._R_StoW @ p_B0inS

    def _track(self, fr: Frame, st: FrameStats) -> list[PoseEstimate]:
        o = self.options.track
        t0 = time.perf_counter()
        dt = max(fr.t - self._last_t, 0.0)
        lost = self.state == "lost"
        if lost:
            kfs = self.map.recent_keyframes(o.reloc_keyframes)
            p_pred, window = self._last_p, o.reloc_window_deg
        else:
            kfs = self.map.recent_keyframes(o.local_keyframes)
            p_pred = self._last_p + o.velocity_damping * self._v * dt
            window = o.window_deg
        tr = track(self.map, fr, p_pred, kfs, window, o, self.focal, self.camera, self.rng)
        if not tr.ok and not lost:  # one more try, as a relocalisation
            kfs = self.map.recent_keyframes(o.reloc_keyframes)
            tr = track(self.map, fr, self._last_p, kfs, o.reloc_window_deg, o, self.focal,
                       self.camera, self.rng)
            lost = True
        t1 = time.perf_counter()
        st.ms["track"] = (t1 - t0) * 1e3
        st.matches, st.inliers = tr.matches, tr.inliers
        st.compared, st.possible = tr.compared, tr.possible
        if not tr.ok:
            self.state = st.state = "lost"
            self.counts["lost_frames"] += 1
            self.segments.lost()
            if not self._lost_run:
                self._t_lost = fr.t
            self._lost_run += 1
            if 0 < o.new_map_after_lost <= self._lost_run and self.options.scale.restartable:
                return self._new_map(fr.t)
            return []
        gap = fr.t - self._prev_frame_t > o.max_frame_gap_s > 0
        if self._lost_run or gap:  # back after a loss or a gap: a new segment, same map
            end = self._t_lost if self._lost_run else self._prev_frame_t
            self.segments.end(end, "lost" if self._lost_run else "frame gap")
            self.segments.start(fr.t, self._map_index,
                                "relocalised" if self._lost_run else "after a frame gap")
        self._lost_run = 0
        if lost:
            self.counts["relocalisations"] += 1
            self._v[:] = 0.0
        self.state = st.state = "tracking"
        self._set_pose(fr.t, tr.R_CtoS, tr.p_CinS, reset_velocity=lost)
        if self.gyro is not None:
            self.gyro.seat(fr.t, tr.R_CtoS @ self.R_CtoB.T)
        if self._need_keyframe(fr, tr):
            self._add_keyframe(fr, tr)
            st.keyframe = True
        out = self._imu_scale(fr, st, tr.R_CtoS, tr.p_CinS)
        st.ms["keyframe"] = (time.perf_counter() - t1) * 1e3
        return out

    def _need_keyframe(self, fr: Frame, tr: TrackResult) -> bool:
        o = self.options.track
        since = fr.t - self._last_kf_t
        if since <= 0 or not self.map.keyframes:
            return False
        last = self.map.keyframes[max(self.map.keyframes)]
        disp, frac = keyframe_disparity_deg(self.map, last, tr, tr.R_CtoS, fr.feats.f_C)
        if tr.inliers < o.kf_emergency_inliers and frac < o.kf_min_tracked_frac:
            return True  # about to be lost as the map leaves the view: no rate limit
        if since < o.kf_min_interval_s:
            return False
        if disp >= o.kf_disparity_deg or frac < o.kf_min_tracked_frac:
            return True
        return (tr.inliers < o.kf_min_inliers
                and fr.t - self._last_kf_t >= o.kf_min_interval_thin_s)

    def _add_keyframe(self, fr: Frame, tr: TrackResult) -> None:
        m = self.map
        with m.lock:
            previous = m.recent_keyframes(self.options.track.triangulate_with)[::-1]
            kf = m.add_keyframe(fr.t, tr.R_CtoS, tr.p_CinS, fr.feats.uv, fr.feats.f_C,
                                fr.feats.desc)
            for lm_id, feat in zip(tr.lm_ids, tr.feat_idx, strict=True):
                if int(lm_id) in m.landmarks:
                    m.associate(kf, int(feat), int(lm_id))
                    m.landmarks[int(lm_id)].desc = fr.feats.desc[feat].copy()
        for prev in previous:  # newest first; each takes the features still unmatched
            new_landmarks(m, prev, kf, self.options.track, self.focal)
        with m.lock:
            m.cull()
        self.counts["keyframes"] += 1
        self._last_kf_t = fr.t
        self._submit_ba()

    def _submit_ba(self) -> None:
        if not self.options.optimiser.enabled or self.ba.busy:
            return
        prob = build_problem(self.map, self.options.optimiser)
        if prob is not None:
            self.ba.submit(prob)

    def _set_pose(self, t: float, R: np.ndarray, p: np.ndarray, reset_velocity: bool) -> None:
        if self._last_p is not None and not reset_velocity and t > self._last_t:
            v = (p - self._last_p) / (t - self._last_t)
            self._v = 0.5 * self._v + 0.5 * v
        elif reset_velocity:
            self._v = np.zeros(3)
        self._last_R, self._last_p, self._last_t = R, np.asarray(p, float).copy(), t

    def _pose_estimate(self, t: float, R_CtoS: np.ndarray, p_CinS: np.ndarray) -> PoseEstimate:
        R_BtoS = R_CtoS @ self.R_CtoB.T
        p_BinS = p_CinS - R_BtoS @ self.p_CinB
        p_W = self._R_StoW @ p_BinS + self._p_offset
        q = R_to_quat(self._R_StoW @ R_BtoS)
        return PoseEstimate(t, p_W, q, self.name, True)

    # --- reporting --------------------------------------------------------------------------
    def rejected(self) -> dict[str, int]:
        """Frames that gave no pose before tracking, by reason (preprocessing's and ours)."""
        out = dict(self.preprocess.rejected)
        for reason in ("no_attitude", "out_of_order"):
            if self.counts[reason]:
                out[reason] = self.counts[reason]
        if self.no_motion:
            out["no_motion"] = self.no_motion
        if self.low_parallax:
            out["low_parallax"] = self.low_parallax
        return out

    def status(self, max_lost_s: float = MAX_LOST_S) -> dict:
        """Initialised or not, the longest lost episode and the outcome (vislam/status.py)."""
        return estimator_status(self.stats, self.counts, self.rejected(), max_lost_s)

    def summary(self) -> dict:
        """Counts, per-stage timing (ms) and per-frame means, JSON-serialisable."""
        return slam_summary(self)

    def close(self) -> None:
        self.ba.close()
