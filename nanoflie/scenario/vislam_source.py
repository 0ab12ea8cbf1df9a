"""Scenario options of the VI-SLAM pose source (``pose_source.vislam``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from nanoflie.core.config import bounded
from nanoflie.estimation.vislam.options import SlamOptions
from nanoflie.sim.sensors.options import PalCameraOptions


@dataclass(frozen=True)
class LagCompensationOptions:
    """The pose the controller gets: the SLAM's latest, propagated forward (``predict``).

    ``mode``: ``off`` hands on the SLAM's poses as they are; ``velocity`` moves the latest
    SLAM position from its capture time to the delivery time plus ``lead_s`` at constant
    velocity; ``imu`` integrates the onboard accelerometer (rotated by the onboard attitude,
    gravity removed) from the capture time to the newest IMU sample, then constant velocity.
    ``velocity``: ``slam`` is the SLAM's own estimate (frame-to-frame differences, averaged),
    ``filter`` an IMU-driven Kalman filter corrected by the SLAM positions.
    ``output_hz`` > 0 delivers predictions at that rate, on a clock from t = 0 (at 100 Hz the
    setpoint clock, so each prediction goes out with its setpoint), instead of once per frame.
    Nothing is predicted from a pose captured more than ``max_age_s`` ago or after the SLAM
    has reported itself lost, and the scored SLAM poses are never predicted.
    See docs/vislam.md, "Lag compensation".
    """

    mode: Literal["off", "velocity", "imu"] = "off"
    velocity: Literal["slam", "filter"] = "slam"
    lead_s: float = bounded(0.0, 0.0, 1.0, "predict past the delivery time by this")
    output_hz: float = bounded(0.0, 0.0, 1000.0, "0: one prediction per frame")
    max_age_s: float = bounded(0.2, 0.0, 5.0, "no prediction from an older SLAM pose")
    filter_accel_sigma_m_s2: float = bounded(1.0, 1e-3, 100.0, "IMU + tilt error, process noise")
    filter_meas_sigma_m: float = bounded(0.01, 1e-4, 1.0, "SLAM position noise")
    filter_gate_m: float = bounded(0.3, 0.0, 10.0, "a larger innovation restarts the filter")


@dataclass(frozen=True)
class VislamSourceOptions:
    """How the VI-SLAM runs when it is the flight's pose source.

    ``control_from``: ``vislam`` flies on the SLAM's poses; ``mocap`` flies on
    ``pose_source.mocap`` while the SLAM runs open loop and is scored against ground truth
    (the thesis evaluation, sec. 7.3.1). ``bootstrap``: before the map exists, ``mocap`` poses
    stand in for the hand that holds and lifts the vehicle in the thesis start procedure;
    ``none`` sends nothing until the SLAM has initialised.
    ``anchor_to_start``: the world frame of the poses puts the first keyframe's body where the
    vehicle rests at t = 0, with ``world.start_yaw_deg`` (the pose the vehicle is held at).
    """

    camera_name: str = "cf/pal"
    camera: PalCameraOptions = field(default_factory=PalCameraOptions)
    start_s: float = bounded(0.1, 0.0, 60.0, "first frame's older field")
    processing_latency_s: float = bounded(0.02, 0.0, 1.0, "modelled host time per frame")
    control_from: Literal["vislam", "mocap"] = "vislam"
    bootstrap: Literal["mocap", "none"] = "mocap"
    anchor_to_start: bool = True
    reference_baro: bool = True  # use the base-station barometer when the vehicle has one
    baseline_from_takeoff: bool = True  # fixed_baseline: the lift = takeoff height - start z
    slam: SlamOptions = field(default_factory=SlamOptions)
    predict: LagCompensationOptions = field(default_factory=LagCompensationOptions)
