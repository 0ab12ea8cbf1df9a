"""Scenario options of the VI-SLAM pose source (``pose_source.vislam``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from nanoflie.estimation.vislam.manager import SlamOptions
from nanoflie.sim.sensors.pal import PalCameraOptions

from nanoflie.config import bounded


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
