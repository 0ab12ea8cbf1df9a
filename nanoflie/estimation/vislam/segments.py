"""The estimator's segments: one per map, from its first map to its loss or the end of the run.

A lost SLAM first tries to relocalise in its map; after ``TrackOptions.new_map_after_lost``
lost frames in a row it drops the map and starts a new one, initialised as the first one was
(vislam/motion_start.py on a raw IMU). Each map is a segment with its own frame and scale, so
poses of different segments are scored separately (``sources/offline_slam.py``). A segment's
record: ``index``, ``t_start`` (its first map), ``t_first_pose`` / ``t_last_pose``, ``poses``,
``lost_frames`` (inside it), ``relocalisations``, ``scale`` (method, value, std when the IMU gave
it) and ``ended`` (``"new map"`` or ``"end of run"``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class Segment:
    index: int
    t_start: float
    t_first_pose: float | None = None
    t_last_pose: float | None = None
    poses: int = 0
    lost_frames: int = 0
    relocalisations: int = 0
    ended: str = "end of run"
    t_end: float | None = None
    scale: dict = field(default_factory=dict)


class SegmentLog:
    """Segments in time order; the last one is the current map's."""

    def __init__(self) -> None:
        self.segments: list[Segment] = []

    @property
    def current(self) -> Segment | None:
        return self.segments[-1] if self.segments else None

    @property
    def new_maps(self) -> int:
        """Maps started after the first one (re-initialisations)."""
        return max(len(self.segments) - 1, 0)

    def start(self, t: float) -> Segment:
        seg = Segment(len(self.segments), float(t))
        self.segments.append(seg)
        return seg

    def poses(self, ts: list[float]) -> None:
        seg = self.current
        if seg is None or not ts:
            return
        seg.poses += len(ts)
        lo, hi = min(ts), max(ts)
        seg.t_first_pose = lo if seg.t_first_pose is None else min(seg.t_first_pose, lo)
        seg.t_last_pose = hi if seg.t_last_pose is None else max(seg.t_last_pose, hi)

    def lost(self) -> None:
        if self.current is not None:
            self.current.lost_frames += 1

    def relocalised(self) -> None:
        if self.current is not None:
            self.current.relocalisations += 1

    def end(self, t: float, why: str) -> None:
        if self.current is not None:
            self.current.ended, self.current.t_end = why, float(t)

    def summary(self) -> list[dict]:
        return [asdict(s) for s in self.segments]
