"""The estimator's segments: the stretches it tracked, between losses.

A lost SLAM first tries to relocalise in its map; after ``TrackOptions.new_map_after_lost``
lost frames in a row it drops the map and starts a new one, initialised as the first one was
(vislam/motion_start.py on a raw IMU). A segment starts with a map (``how``: ``"first map"``,
``"new map"``), with a relocalisation after a loss (``"relocalised"``, same ``map``) or with the
first frame tracked after ``TrackOptions.max_frame_gap_s`` without frames (``"after a frame
gap"``, same map), and ends with a loss (``ended``: ``"lost"``, ``"new map"``), the gap
(``"frame gap"``) or the run (``"end of run"``).
Each map has its own frame and scale, so poses of different maps are scored separately
(``sources/vislam_segments.py``). A record: ``index``, ``map``, ``how``, ``t_start``,
``t_first_pose`` / ``t_last_pose``, ``poses``, ``lost_frames`` (after it, before the next),
``ended``, ``t_end`` and ``scale`` (method, value, the IMU's try).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class Segment:
    index: int
    map: int
    how: str
    t_start: float
    t_first_pose: float | None = None
    t_last_pose: float | None = None
    poses: int = 0
    lost_frames: int = 0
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
        return len({s.map for s in self.segments[1:] if s.how == "new map"})

    def start(self, t: float, map_index: int, how: str) -> Segment:
        seg = Segment(len(self.segments), map_index, how, float(t))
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

    def end(self, t: float, why: str) -> None:
        if self.current is not None:
            self.current.ended, self.current.t_end = why, float(t)

    def summary(self) -> list[dict]:
        return [asdict(s) for s in self.segments]
