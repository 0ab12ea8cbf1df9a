"""Scenario options of the Kinect pose source (``pose_source.kinect``).

The source renders the Kinect in the MuJoCo world, runs :class:`KinectTracker` on each depth
frame and hands the controller the pose named by ``control``. Defaults follow the thesis setup
(sec. 7.4.2): a ceiling Kinect at 2.5 m looking down, 30 Hz, about 20 ms from capture to pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from nanoflie.core.config import bounded
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KinectIntrinsics
from nanoflie.estimation.kinect.options import KinectTrackerOptions
from nanoflie.sim.sensors.options import KinectNoiseOptions, KinectRigOptions

Mode = Literal["raw", "filtered", "both"]
Control = Literal["raw", "filtered", "truth"]


@dataclass(frozen=True)
class MarkerOptions:
    """A paper cube on the vehicle that enlarges its silhouette (thesis fig. 6.7); visual only."""

    size_m: float = bounded(0.0, 0.0, 0.2, "edge length; 0: no marker")
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.03)  # centre in the body frame B


@dataclass(frozen=True)
class ClutterObject:
    """A box or sphere in view, moved along ``track`` (a MuJoCo mocap body; visual only).

    ``track`` lists (t, x, y, z) waypoints in W; the position is interpolated linearly in time
    and held before the first and after the last. One waypoint: a static object.
    """

    shape: Literal["box", "sphere"] = "box"
    size_m: tuple[float, float, float] = (0.05, 0.05, 0.05)  # half sizes (sphere: radius first)
    track: tuple[tuple[float, float, float, float], ...] = ((0.0, 2.0, 0.0, 0.05),)
    rgba: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)

    def __post_init__(self) -> None:
        if not self.track:
            raise ScenarioError("a clutter object needs at least one (t, x, y, z) waypoint",
                                key="pose_source.kinect.clutter.track")
        ts = [w[0] for w in self.track]
        if any(b <= a for a, b in zip(ts, ts[1:], strict=False)):
            raise ScenarioError(f"clutter track times must increase, got {ts}",
                                key="pose_source.kinect.clutter.track")
        if min(self.size_m) <= 0.0:
            raise ScenarioError(f"clutter size_m must be positive, got {self.size_m}",
                                key="pose_source.kinect.clutter.size_m")


@dataclass(frozen=True)
class OverlayOptions:
    """PNG frames of the detection overlay (thesis fig. 6.8a); off while ``dir`` is empty."""

    dir: str = ""
    every: int = bounded(30, 1, 100000, "save every N-th processed frame")


@dataclass(frozen=True)
class KinectSourceOptions:
    """Where the Kinect is and how its tracker runs when it is the flight's pose source.

    ``mode`` is what the tracker computes (``both`` runs the thesis detector and the tracking
    filter on the same frames, so they are compared in one run); ``control`` is the pose the
    controller gets (``truth``: ideal motion capture from ``pose_source.mocap``, the tracker
    only evaluated, e.g. to sweep the range beyond where the Kinect sees the vehicle).
    """

    mount: Literal["ceiling", "table"] = "ceiling"
    height_m: float = bounded(2.5, 0.1, 5.0, "height of the optical centre")
    xy_m: tuple[float, float] | None = None  # None: the mount's default (ceiling 0, 0)
    rate_hz: float = bounded(30.0, 1.0, 60.0, "depth frame rate")
    lag_s: float = bounded(0.02, 0.0, 0.5, "capture to pose at the host (thesis Table 7.5)")
    resolution: tuple[int, int] = (640, 480)  # rendered and tracked; 640x480 / n
    add_noise: bool = True
    noise: KinectNoiseOptions = field(default_factory=KinectNoiseOptions)
    mode: Mode = "both"
    control: Control = "filtered"
    tracker: KinectTrackerOptions = field(default_factory=KinectTrackerOptions)
    extrinsic_from_mount: bool = True  # False: use tracker.T_KtoW as given (calibrated)
    takeoff_prior: bool = True  # the start pose feeds the controller until a first detection
    output_hz: float = bounded(0.0, 0.0, 1000.0, "control filtered: also send the filter's "
                               "prediction at this rate between frames (0: once per frame)")
    marker: MarkerOptions = field(default_factory=MarkerOptions)
    clutter: tuple[ClutterObject, ...] = ()
    overlay: OverlayOptions = field(default_factory=OverlayOptions)
    wrong_position_m: float = bounded(0.15, 0.01, 10.0, "a pose this far from truth is wrong")

    def __post_init__(self) -> None:
        w, h = self.resolution
        if (640 % w or 480 % h or 640 // w != 480 // h or w < 80):
            raise ScenarioError(f"resolution must be 640x480 divided by an integer "
                                f"(640x480, 320x240, 160x120), got {w}x{h}",
                                key="pose_source.kinect.resolution")
        if self.control in ("raw", "filtered") and self.mode not in (self.control, "both"):
            raise ScenarioError(f"control {self.control!r} needs mode {self.control!r} or "
                                f"'both', got mode {self.mode!r}", key="pose_source.kinect.control")

    @property
    def downscale(self) -> int:
        return 640 // self.resolution[0]


def scaled_intrinsics(opts: KinectSourceOptions) -> KinectIntrinsics:
    """Kinect v1 intrinsics at the rendered resolution (pixel centres kept consistent)."""
    base = opts.noise.intrinsics
    s = opts.downscale
    if s == 1:
        return base
    return replace(
        base,
        width=base.width // s,
        height=base.height // s,
        fx=base.fx / s,
        fy=base.fy / s,
        cx=(base.cx + 0.5) / s - 0.5,
        cy=(base.cy + 0.5) / s - 0.5,
    )


def kinect_rig_options(opts: KinectSourceOptions) -> KinectRigOptions:
    """The rendered Kinect's options for ``pose_source.kinect``: at the source's resolution."""
    s = opts.downscale
    noise = replace(
        opts.noise,
        intrinsics=scaled_intrinsics(opts),
        window_px=max(1, (opts.noise.window_px // s) | 1),
    )
    return KinectRigOptions(noise=noise, latency_s=opts.lag_s, add_noise=opts.add_noise)
