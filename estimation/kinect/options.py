"""Scenario options of the Kinect pose source (``pose_source.kinect``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class KinectSourceOptions:
    """Where the Kinect is and how its tracker runs when it is the flight's pose source."""
