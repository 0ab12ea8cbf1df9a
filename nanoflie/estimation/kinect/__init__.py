"""Kinect tracker (thesis sec. 4.2.2, 6.5.2): background, detector, filter, calibration."""

from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1, KinectIntrinsics
from nanoflie.estimation.kinect.background import BackgroundModel, BackgroundOptions
from nanoflie.estimation.kinect.calibration import ExtrinsicFit, estimate_extrinsic
from nanoflie.estimation.kinect.detector import (
    Detection,
    DetectionResult,
    Detector,
    DetectorOptions,
)
from nanoflie.estimation.kinect.filter import FilterOptions, PositionFilter
from nanoflie.estimation.kinect.tracker import KinectTracker, KinectTrackerOptions

__all__ = [
    "KINECT_V1", "BackgroundModel", "BackgroundOptions", "Detection", "DetectionResult",
    "Detector", "DetectorOptions", "ExtrinsicFit", "FilterOptions", "KinectIntrinsics",
    "KinectTracker", "KinectTrackerOptions", "PositionFilter", "estimate_extrinsic",
]
