"""Options of nanoflie.estimation.kinect, apart from the implementations."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KinectIntrinsics

Selection = Literal["furthest_from_background", "nearest_camera", "nearest_previous"]

CEILING_T_KtoW = (1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 2.5, 0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class BackgroundOptions:
    n_frames: int = bounded(60, 1, 1000, "frames in the ring buffer (2 s at 30 Hz)")
    invalid_depth_m: float = bounded(10.0, 0.1, 1000.0, "inf, NaN and 0 read as this range")


@dataclass(frozen=True)
class DetectorOptions:
    """Segmentation and component filtering; sizes suit a Crazyflie with a paper marker."""

    intrinsics: KinectIntrinsics = field(default_factory=KinectIntrinsics)
    delta_min_m: float = bounded(0.10, 0.0, 5.0, "minimum distance in front of the background")
    opening_px: int = bounded(3, 0, 15, "opening kernel size (0: none)")
    min_radius_px: float = bounded(2.0, 0.5, 100.0, "stop at components thinner than this")
    min_radius_m: float = bounded(0.01, 0.0, 1.0, "inscribed silhouette radius, metric")
    max_radius_m: float = bounded(0.06, 0.0, 2.0)
    min_depth_m: float = bounded(0.5, 0.0, 10.0)
    max_depth_m: float = bounded(4.0, 0.1, 20.0, "beyond this the Kinect is unreliable (sec 7.2)")
    depth_disk_px: float = bounded(3.0, 0.0, 50.0, "radius of the median-depth disk")
    surface_to_centre_m: float = bounded(0.0, -0.5, 0.5, "push the point along the ray")
    selection: Selection = "furthest_from_background"
    downsample: int = bounded(2, 1, 4, "work on a mask reduced by this factor")
    max_components: int = bounded(64, 1, 10000)
    merge_distance_m: float = bounded(0.1, 0.0, 1.0, "merge parts closer than this (0: off)")


@dataclass(frozen=True)
class FilterOptions:
    accel_sigma_m_s2: float = bounded(4.0, 0.0, 100.0, "white acceleration (process) noise")
    meas_sigma_m: float = bounded(0.02, 1e-4, 1.0, "position measurement noise, per axis")
    init_velocity_sigma_m_s: float = bounded(1.0, 0.0, 100.0)
    gate_probability: float = bounded(0.999, 0.5, 0.999999, "chi-square gate, 3 dof")
    max_coast_s: float = bounded(0.3, 0.0, 10.0, "predict this long without updates, then lost")
    output_lead_s: float = bounded(0.02, 0.0, 1.0, "predict past t_receive by the pipeline lag")
    # ``cv``: the delivered pose is the filter's state at constant velocity; ``imu``: the
    # filter's position at the last accepted frame, propagated with the onboard accelerometer
    # to the newest IMU sample, then at the velocity of an IMU-driven filter (vislam.predict)
    prediction: Literal["cv", "imu"] = "cv"
    imu_accel_sigma_m_s2: float = bounded(1.0, 1e-3, 100.0, "imu: accelerometer + tilt error")
    imu_gate_m: float = bounded(0.3, 0.0, 10.0, "imu: a larger innovation rebases its filter")


@dataclass(frozen=True)
class KinectTrackerOptions:
    background: BackgroundOptions = field(default_factory=BackgroundOptions)
    detector: DetectorOptions = field(default_factory=DetectorOptions)
    filter: FilterOptions = field(default_factory=FilterOptions)
    T_KtoW: tuple[float, ...] = CEILING_T_KtoW  # 16 values, row-major; p_W = T [p_K, 1]
    mode: Literal["raw", "filtered", "both"] = "filtered"
    imu_yaw_offset_deg: float = bounded(0.0, -180.0, 180.0, "IMU yaw to world yaw")
    attitude_buffer: int = bounded(64, 2, 10000, "attitude samples kept for interpolation")

    def __post_init__(self) -> None:
        T = np.asarray(self.T_KtoW, float)
        if T.size != 16:
            raise ScenarioError(
                f"T_KtoW needs 16 values (a row-major 4x4), got {T.size}", key="kinect.T_KtoW"
            )
        T = T.reshape(4, 4)
        R = T[:3, :3]
        if not (
            np.allclose(R @ R.T, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0
            and np.allclose(T[3], [0, 0, 0, 1])
        ):
            raise ScenarioError(
                "T_KtoW is not a rigid transform (rotation block must be "
                "orthonormal with det +1, last row 0 0 0 1)",
                key="kinect.T_KtoW",
            )

    @property
    def T_KtoW_matrix(self) -> np.ndarray:
        return np.asarray(self.T_KtoW, float).reshape(4, 4)
