"""Kinect tracker: depth-image detection plus the onboard attitude, as a pose estimator.

``KinectTracker.feed(message)`` takes :class:`~nanoflie.core.messages.DepthFrame` (float32 metres;
NaN, inf and 0 invalid; simulated or real) and :class:`~nanoflie.core.messages.Attitude` (onboard
estimate). The first ``background.n_frames`` depth frames build the background and return no
pose (keep the vehicle out of view, or landed away from where it will fly). Afterwards each
depth frame returns a pose (thesis eq. 4.29): position p_W = T_KtoW [p_K, 1] from the detection,
rotation from the onboard attitude interpolated to the capture time (rotated by
``imu_yaw_offset_deg`` about world z, to align the IMU's yaw with W).

``mode`` chooses what comes back per depth frame:

- ``"raw"``: the thesis tracker; source ``"kinect_raw"``, t = t_capture, valid=False with a NaN
  position when nothing is detected;
- ``"filtered"`` (default): the gated constant-velocity filter (:mod:`.filter`); source
  ``"kinect_filtered"``, predicted to t = t_receive + ``filter.output_lead_s``, coasting over
  missed frames up to ``filter.max_coast_s``;
- ``"both"``: ``[raw, filtered]`` for the same frame.

With ``filter.prediction: imu`` the tracker also takes :class:`~nanoflie.core.messages.ImuSample`
and the filtered pose is IMU-aided (:meth:`KinectTracker.filtered_position`); gating, coasting
and the raw path are unchanged.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np

from nanoflie.core.config import to_dict
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.errors import FrameError
from nanoflie.core.geometry.rotation import quat_mul, quat_to_R, slerp
from nanoflie.core.messages import Attitude, DepthFrame, ImuSample, PoseEstimate
from nanoflie.estimation.kinect.background import BackgroundModel
from nanoflie.estimation.kinect.detector import DetectionResult, Detector
from nanoflie.estimation.kinect.filter import PositionFilter
from nanoflie.estimation.kinect.options import (
    KinectTrackerOptions,
)
from nanoflie.estimation.vislam.predict import PosePredictor

log = logging.getLogger(__name__)

# Ceiling mount at (0, 0, 2.5) looking down: K x = W x, K y = -W y, K z = -W z (row-major).




class KinectTracker:
    """Pose estimator from Kinect depth frames and onboard attitude (see module docstring)."""

    name = "kinect"

    def __init__(
        self, opts: KinectTrackerOptions | None = None, gravity: float = GRAVITY_M_S2
    ) -> None:
        self.opts = opts or KinectTrackerOptions()
        self.T_KtoW = self.opts.T_KtoW_matrix
        self.background = BackgroundModel(self.opts.background)
        self.detector = Detector(self.opts.detector)
        self.filter = PositionFilter(self.opts.filter)
        fo = self.opts.filter
        # IMU-aided delivery: the VI-SLAM's predictor, fed this filter's accepted positions
        self.imu: PosePredictor | None = None
        if fo.prediction == "imu":
            self.imu = PosePredictor(
                "imu",
                "filter",
                np.inf,
                fo.imu_accel_sigma_m_s2,
                fo.meas_sigma_m,
                fo.imu_gate_m,
                gravity,
            )
        self._inits = 0
        self._attitudes: deque[tuple[float, np.ndarray]] = deque(maxlen=self.opts.attitude_buffer)
        self._prev_p_K: np.ndarray | None = None
        self.last_result: DetectionResult | None = None
        yaw = np.radians(self.opts.imu_yaw_offset_deg)
        self._q_yaw = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        log.info("KinectTracker options: %s", to_dict(self.opts))

    def feed(self, message: object) -> list[PoseEstimate]:
        if isinstance(message, Attitude):
            self._attitudes.append((float(message.t), np.asarray(message.q_WtoB_wxyz, float)))
            return []
        if isinstance(message, ImuSample):
            if self.imu is not None and self._attitudes:
                R_BtoW = quat_to_R(self.attitude_at(message.t))
                self.imu.on_imu(message.t, message.acc_B_m_s2, R_BtoW)
            return []
        if isinstance(message, DepthFrame):
            return self._depth(message)
        return []

    def attitude_at(self, t: float) -> np.ndarray:
        """Onboard attitude at ``t``: slerp between neighbours, held outside the buffer.

        Identity before any attitude arrived.
        """
        if not self._attitudes:
            return self._q_yaw.copy()
        ts = [a[0] for a in self._attitudes]
        i = int(np.searchsorted(ts, t))
        if i <= 0:
            q = self._attitudes[0][1]
        elif i >= len(ts):
            q = self._attitudes[-1][1]
        else:
            (t0, q0), (t1, q1) = self._attitudes[i - 1], self._attitudes[i]
            q = slerp(q0, q1, (t - t0) / (t1 - t0) if t1 > t0 else 1.0)[0]
        q = quat_mul(self._q_yaw, q)
        return q / np.linalg.norm(q)

    def to_world(self, p_K: np.ndarray) -> np.ndarray:
        return self.T_KtoW[:3, :3] @ np.asarray(p_K, float) + self.T_KtoW[:3, 3]

    def _depth(self, frame: DepthFrame) -> list[PoseEstimate]:
        z = np.asarray(frame.depth_m)
        if z.ndim != 2:
            raise FrameError(f"DepthFrame.depth_m must be (H, W), got shape {z.shape}")
        if not self.background.ready:
            self.background.add(z)
            return []
        res = self.detector.detect(z, self.background.background, self._prev_p_K)
        self.last_result = res
        out: list[PoseEstimate] = []
        if self.opts.mode in ("raw", "both"):
            out.append(self._raw(frame, res))
        if self.opts.mode in ("filtered", "both"):
            out.append(self._filtered(frame, res))
        return out

    def _raw(self, frame: DepthFrame, res: DetectionResult) -> PoseEstimate:
        q = self.attitude_at(frame.t_capture)
        if res.chosen is None:
            return PoseEstimate(
                t=frame.t_capture,
                p_BinW=np.full(3, np.nan),
                q_WtoB_wxyz=q,
                source="kinect_raw",
                valid=False,
                t_receive=frame.t_receive,
            )
        self._prev_p_K = res.chosen.p_K
        return PoseEstimate(
            t=frame.t_capture,
            p_BinW=self.to_world(res.chosen.p_K),
            q_WtoB_wxyz=q,
            source="kinect_raw",
            valid=True,
            t_receive=frame.t_receive,
        )

    def _filtered(self, frame: DepthFrame, res: DetectionResult) -> PoseEstimate:
        dets = list(res.detections)
        if res.chosen is not None:  # the preferred candidate first: it initialises the filter
            dets.remove(res.chosen)
            dets.insert(0, res.chosen)
        cands = [self.to_world(d.p_K) for d in dets]
        used = self.filter.step(frame.t_capture, cands)
        if used is not None and self.opts.mode == "filtered":
            self._prev_p_K = dets[used].p_K
        if used is not None and self.imu is not None:
            self._imu_update(frame.t_capture, cands[used])
        t_out = frame.t_receive + self.opts.filter.output_lead_s
        valid = self.filter.valid_at(t_out)
        p = self.filter_position(t_out, frame.t_receive) if valid else np.full(3, np.nan)
        return PoseEstimate(
            t=t_out,
            p_BinW=p,
            q_WtoB_wxyz=self.attitude_at(t_out),
            source="kinect_filtered",
            valid=valid,
            t_receive=frame.t_receive,
        )

    def _imu_update(self, t: float, z_W: np.ndarray) -> None:
        """Anchor the IMU prediction on the filter after an accepted measurement ``z_W``.

        A new track (the filter re-initialised) restarts the IMU filter from the track's state.
        """
        assert self.imu is not None and self.filter.state is not None
        if self.filter.inits != self._inits:
            self._inits = self.filter.inits
            self.imu.filter.reset()
        st = self.filter.state
        self.imu.on_pose(t, st.p_W, st.v_W, z_W=z_W)

    def filter_position(self, t: float, t_now: float) -> np.ndarray:
        """The filtered position at ``t`` from what was received by ``t_now``.

        ``prediction: cv``: the filter's state at constant velocity. ``imu``: the filter's
        position at the last accepted frame, integrated with the accelerometer to the newest
        IMU sample (up to ``t``), then at the IMU filter's velocity. Validity (coasting) is
        the caller's: :meth:`PositionFilter.valid_at`.
        """
        if self.imu is not None and self.imu.t_pose is not None:
            p = self.imu.predict(t, t_now)
            if p is not None:
                return p
        return self.filter.predict_position(t)
