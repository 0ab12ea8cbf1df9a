"""Scenario options of the VI-SLAM pose source (``pose_source.vislam``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VislamSourceOptions:
    """How the VI-SLAM runs when it is the flight's pose source."""
