"""The SLAM map: keyframes and landmarks with two-way associations, and culling.

A keyframe keeps its features (bearings in C, descriptors) and, per feature, the landmark id it
observes (-1 for none). A landmark keeps its position in the SLAM frame S, a reference
descriptor and the keyframes observing it (keyframe id -> feature index). Every change goes
through :class:`SlamMap` so both sides stay consistent; the lock guards merges from the
bundle-adjustment thread.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from nanoflie.estimation.vislam.options import MapOptions


@dataclass
class Keyframe:
    id: int
    t: float
    R_CtoS: np.ndarray
    p_CinS: np.ndarray
    uv: np.ndarray
    f_C: np.ndarray
    desc: np.ndarray
    landmark: np.ndarray  # (N,) int64, -1: none

    def f_S(self) -> np.ndarray:
        return self.f_C @ self.R_CtoS.T


@dataclass
class Landmark:
    id: int
    p_inS: np.ndarray
    desc: np.ndarray  # (32,) uint8
    observations: dict[int, int] = field(default_factory=dict)  # keyframe id -> feature index
    predicted: int = 0
    found: int = 0


class SlamMap:
    """Keyframes and landmarks."""

    def __init__(self, options: MapOptions | None = None):
        self.options = options or MapOptions()
        self.keyframes: dict[int, Keyframe] = {}
        self.landmarks: dict[int, Landmark] = {}
        self.lock = threading.Lock()
        self._next_kf = 0
        self._next_lm = 0
        self.culled = 0

    def add_keyframe(self, t: float, R_CtoS: np.ndarray, p_CinS: np.ndarray, uv: np.ndarray,
                     f_C: np.ndarray, desc: np.ndarray) -> Keyframe:
        kf = Keyframe(self._next_kf, t, R_CtoS.copy(), np.asarray(p_CinS, float).copy(), uv,
                      f_C, desc, np.full(len(f_C), -1, np.int64))
        self.keyframes[kf.id] = kf
        self._next_kf += 1
        if len(self.keyframes) > self.options.max_keyframes:
            self.remove_keyframe(min(self.keyframes))
        return kf

    def add_landmark(self, p_inS: np.ndarray, desc: np.ndarray) -> Landmark:
        lm = Landmark(self._next_lm, np.asarray(p_inS, float).copy(), desc.copy())
        self.landmarks[lm.id] = lm
        self._next_lm += 1
        return lm

    def associate(self, kf: Keyframe, feature: int, landmark_id: int) -> None:
        """Two-way link; replaces any landmark the feature observed before."""
        old = int(kf.landmark[feature])
        if old >= 0 and old in self.landmarks:
            self.landmarks[old].observations.pop(kf.id, None)
        lm = self.landmarks[landmark_id]
        prev = lm.observations.get(kf.id)
        if prev is not None and prev != feature:
            kf.landmark[prev] = -1
        kf.landmark[feature] = landmark_id
        lm.observations[kf.id] = feature

    def remove_landmark(self, landmark_id: int) -> None:
        lm = self.landmarks.pop(landmark_id, None)
        if lm is None:
            return
        for kf_id, feat in lm.observations.items():
            kf = self.keyframes.get(kf_id)
            if kf is not None and kf.landmark[feat] == landmark_id:
                kf.landmark[feat] = -1

    def remove_keyframe(self, kf_id: int) -> None:
        kf = self.keyframes.pop(kf_id, None)
        if kf is None:
            return
        for lm_id in kf.landmark[kf.landmark >= 0]:
            lm = self.landmarks.get(int(lm_id))
            if lm is not None:
                lm.observations.pop(kf_id, None)
                if not lm.observations:
                    self.landmarks.pop(lm.id, None)

    def rescale(self, k: float) -> None:
        """Every position multiplied by ``k`` about the origin of S (a new metric scale)."""
        with self.lock:
            for kf in self.keyframes.values():
                kf.p_CinS = k * kf.p_CinS
            for lm in self.landmarks.values():
                lm.p_inS = k * lm.p_inS

    def transform(self, k: float, R: np.ndarray, c: np.ndarray | None = None) -> None:
        """Every pose and point turned by ``R`` about ``c`` (default the origin of S) and
        scaled by ``k`` (a new metric scale and, with gravity found, a gravity-aligned S)."""
        c = np.zeros(3) if c is None else np.asarray(c, float)
        with self.lock:
            for kf in self.keyframes.values():
                kf.p_CinS = c + k * (R @ (kf.p_CinS - c))
                kf.R_CtoS = R @ kf.R_CtoS
            for lm in self.landmarks.values():
                lm.p_inS = c + k * (R @ (lm.p_inS - c))

    def recent_keyframes(self, n: int) -> list[Keyframe]:
        ids = sorted(self.keyframes)[-n:]
        return [self.keyframes[i] for i in ids]

    def local_landmarks(self, keyframes: list[Keyframe]) -> list[int]:
        ids: set[int] = set()
        for kf in keyframes:
            ids.update(int(i) for i in kf.landmark[kf.landmark >= 0])
        return sorted(i for i in ids if i in self.landmarks)

    def cull(self) -> int:
        """Remove landmarks found in too few of the frames that predicted them."""
        o = self.options
        bad = [lm.id for lm in self.landmarks.values()
               if lm.predicted >= o.cull_min_predicted
               and lm.found < o.cull_min_found_ratio * lm.predicted]
        for i in bad:
            self.remove_landmark(i)
        self.culled += len(bad)
        return len(bad)
