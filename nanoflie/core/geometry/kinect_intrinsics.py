"""Kinect v1 IR (depth) camera intrinsics: a pinhole with the structured-light range limits.

Shared by the simulated sensor (``nanoflie.sim.sensors.kinect``) and the tracker; it lives on
the estimation side so that the tracker runs against real depth images without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, slots=True)
class KinectIntrinsics:
    """Kinect v1 IR (depth) camera, pinhole (docs/facts.md "Kinect v1": 640x480, f 575.8)."""

    width: int = 640
    height: int = 480
    fx: float = 575.8
    fy: float = 575.8
    cx: float = 314.5
    cy: float = 235.5
    min_range_m: float = 0.8
    max_range_m: float = 4.0
    baseline_m: float = 0.075

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view of the pinhole, 2 atan(H/2 / fy)."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    @property
    def fb_px_m(self) -> float:
        """Focal length times baseline: disparity in px = fb / z."""
        return self.fx * self.baseline_m

    def backproject(self, u: Any, v: Any, z: Any) -> np.ndarray:
        """Pixel (u, v) with depth z (m) to p_K (..., 3) in the Kinect frame K (eq. 6.6)."""
        u_ = np.asarray(u, dtype=np.float64)
        v_ = np.asarray(v, dtype=np.float64)
        z_ = np.asarray(z, dtype=np.float64)
        return np.stack(
            [(u_ - self.cx) / self.fx * z_, (v_ - self.cy) / self.fy * z_, z_ * np.ones_like(u_)],
            axis=-1,
        )

    def project(self, p_K: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p_K (..., 3) to pixel coordinates (u, v) and depth z."""
        p = np.asarray(p_K, dtype=np.float64)
        z = p[..., 2]
        return self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy, z

    def depth_step_m(self, z: Any, subpixel: int = 8) -> np.ndarray:
        """Depth quantisation step z^2 / (subpixel f b) at depth z."""
        z_ = np.asarray(z, dtype=np.float64)
        return z_**2 / (subpixel * self.fb_px_m)


KINECT_V1 = KinectIntrinsics()
