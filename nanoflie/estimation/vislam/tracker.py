"""Map initialisation, frame tracking, relocalisation and keyframe insertion (thesis 4.1, 6.6).

All bearings are also kept "un-rotated" in the SLAM frame S (``f_S = R_CtoS f_C``, with
R_CtoS from the IMU attitude), so that gating windows and angular disparity measure
translation only.

* :class:`Initialiser`: a reference frame's features are matched into each new frame, each
  within ``window_deg`` of where it was last seen; once the median angular disparity of the
  matches reaches ``min_disparity_deg`` (and ``min_wait_s`` has passed, the start procedure's
  lift), the two-point relative-translation RANSAC gives the baseline direction and the
  inliers are triangulated into the first map. With ``vision_rotation`` (a raw IMU, no
  attitude to trust) the relative rotation comes from the images (five-point RANSAC,
  vislam/motion_start.py) instead, and the disparity de-rotated by it must reach
  ``min_disparity_deg``.
* :class:`Tracker`: landmarks of the recent keyframes are predicted into the frame from the
  IMU rotation and a constant-velocity position, matched within ``window_deg`` and the pose
  solved by the two-point absolute-pose RANSAC with the attitude prior (P3P fallback).
  After a loss, relocalisation uses the landmarks of more keyframes and a wider window.
* :func:`new_landmarks`: a new keyframe's unmatched features are matched with the previous
  keyframe's inside an epipolar band and triangulated (midpoint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nanoflie.estimation.vislam import geometry as geo
from nanoflie.estimation.vislam.features import Features
from nanoflie.estimation.vislam.map import Keyframe, SlamMap
from nanoflie.estimation.vislam.matching import match_gated
from nanoflie.estimation.vislam.motion_start import derotated_parallax_deg, relative_pose_5pt
from nanoflie.estimation.vislam.options import (
    InitOptions,
    TrackOptions,
)
from nanoflie.estimation.vislam.ransac import ransac_absolute_pose, ransac_relative_translation


@dataclass
class Frame:
    """A preprocessed frame with the IMU rotation: features and un-rotated bearings."""

    t: float
    R_CtoS: np.ndarray
    feats: Features
    f_S: np.ndarray


@dataclass
class InitResult:
    ref: Frame
    cur: Frame
    t_unit_S: np.ndarray  # baseline direction, ref camera -> cur camera, in S
    i_ref: np.ndarray
    i_cur: np.ndarray
    points_ref_C: np.ndarray  # unit-baseline points in the ref camera
    disparity_deg: float
    R_C1toC0: np.ndarray  # cur camera in ref camera: the prior's, or the images'
    vision_parallax_deg: float | None = None  # de-rotated by the images' rotation


def focal_px(camera) -> float:
    return float(getattr(camera, "fx", 350.0))


class Initialiser:
    def __init__(self, options: InitOptions, focal: float, rng: np.random.Generator,
                 vision_rotation: bool = False):
        self.options = options
        self.vision_rotation = vision_rotation
        self.focal = focal
        self.rng = rng
        self.ref: Frame | None = None
        self._last_f_S: np.ndarray | None = None
        self.attempts = 0
        self.disparity_deg = 0.0
        self.tracked = 0

    def reset(self) -> None:
        self.ref = None

    def step(self, frame: Frame) -> InitResult | None:
        o = self.options
        if self.ref is None or len(self.ref.feats) < o.min_tracked:
            self._set_ref(frame)
            return None
        ref = self.ref
        m = match_gated(ref.feats.desc, self._last_f_S, frame.feats.desc, frame.f_S,
                        math.radians(o.window_deg), o.match)
        self.tracked = len(m)
        if len(m) < o.min_tracked:
            self._set_ref(frame)
            return None
        self._last_f_S[m.i] = frame.f_S[m.j]
        disp = np.degrees(np.arccos(np.clip(np.sum(ref.f_S[m.i] * frame.f_S[m.j], 1), -1, 1)))
        self.disparity_deg = float(np.median(disp))
        if self.disparity_deg < o.min_disparity_deg or frame.t - ref.t < o.min_wait_s:
            return None
        self.attempts += 1
        b0, b1 = ref.feats.f_C[m.i], frame.feats.f_C[m.j]
        thr = geo.pixel_threshold_to_error(o.threshold_px, self.focal)
        par = None
        if self.vision_rotation:
            rel = relative_pose_5pt(b0, b1, thr, self.rng)
            if rel is None:
                return None
            R_C1toC0, t_C1inC0, mask = rel.R_C1toC0, rel.t_C1inC0, rel.inlier_mask
            par = derotated_parallax_deg(b0[mask], b1[mask], R_C1toC0)
            if par < o.min_disparity_deg:
                return None
        else:
            R_C1toC0 = ref.R_CtoS.T @ frame.R_CtoS
            res = ransac_relative_translation(b0, b1, R_C1toC0, thr, self.rng, o.ransac)
            if not res.ok:
                return None
            t_C1inC0, mask = res.t_C1inC0, res.inlier_mask
        inl = np.flatnonzero(mask)
        tri = geo.triangulate_midpoint(b0[inl], b1[inl], R_C1toC0, t_C1inC0,
                                       o.min_parallax_deg, max_error=4.0 * thr)
        ok = inl[tri.valid]
        if len(ok) < o.min_points:
            return None
        return InitResult(ref, frame, ref.R_CtoS @ t_C1inC0, m.i[ok], m.j[ok],
                          tri.points_C0[tri.valid], self.disparity_deg, R_C1toC0, par)

    def _set_ref(self, frame: Frame) -> None:
        self.ref = frame
        self._last_f_S = frame.f_S.copy()


@dataclass
class TrackResult:
    ok: bool
    R_CtoS: np.ndarray | None = None
    p_CinS: np.ndarray | None = None
    lm_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    feat_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    matches: int = 0
    inliers: int = 0
    candidates: int = 0
    compared: int = 0
    possible: int = 0
    used_p3p: bool = False


def track(smap: SlamMap, frame: Frame, p_pred: np.ndarray, keyframes: list[Keyframe],
          window_deg: float, opts: TrackOptions, focal: float, camera,
          rng: np.random.Generator) -> TrackResult:
    """Pose of ``frame`` against the landmarks of ``keyframes`` (positions predicted)."""
    with smap.lock:
        ids = np.asarray(smap.local_landmarks(keyframes), np.int64)
        if len(ids) < opts.min_inliers:
            return TrackResult(False, candidates=len(ids))
        X = np.stack([smap.landmarks[i].p_inS for i in ids])
        D = np.stack([smap.landmarks[i].desc for i in ids])
    x_C = (X - p_pred) @ frame.R_CtoS
    _, vis = camera.project(x_C)
    ids, X, D = ids[vis], X[vis], D[vis]
    with smap.lock:
        for i in ids:
            lm = smap.landmarks.get(int(i))
            if lm is not None:
                lm.predicted += 1
    if len(ids) < opts.min_inliers:
        return TrackResult(False, candidates=len(ids))
    d = X - p_pred
    f_pred = d / np.linalg.norm(d, axis=1, keepdims=True)
    m = match_gated(D, f_pred, frame.feats.desc, frame.f_S, math.radians(window_deg), opts.match)
    out = TrackResult(False, matches=len(m), candidates=len(ids), compared=m.compared,
                      possible=m.possible)
    if len(m) < opts.min_inliers:
        return out
    thr = geo.pixel_threshold_to_error(opts.threshold_px, focal)
    res = ransac_absolute_pose(frame.feats.f_C[m.j], X[m.i], frame.R_CtoS, thr, rng, opts.ransac)
    if not res.ok:
        return out
    inl = res.inlier_mask
    out.ok = int(inl.sum()) >= opts.min_inliers
    out.R_CtoS, out.p_CinS = res.R_CtoW, res.p_CinW
    out.lm_ids, out.feat_idx = ids[m.i[inl]], m.j[inl]
    out.inliers = int(inl.sum())
    out.used_p3p = bool(res.used_p3p)
    with smap.lock:
        for i in out.lm_ids:
            lm = smap.landmarks.get(int(i))
            if lm is not None:
                lm.found += 1
    return out


def keyframe_disparity_deg(smap: SlamMap, kf: Keyframe, tr: TrackResult, R_CtoS: np.ndarray,
                           f_C: np.ndarray) -> tuple[float, float]:
    """(median disparity to ``kf`` of the tracked landmarks it sees, fraction it still sees)."""
    with smap.lock:
        feats = [smap.landmarks[int(i)].observations.get(kf.id) if int(i) in smap.landmarks
                 else None for i in tr.lm_ids]
    sel = np.array([f is not None for f in feats], bool)
    n_kf = int(np.count_nonzero(kf.landmark >= 0))
    if not sel.any() or n_kf == 0:
        return 0.0, 0.0
    fk = kf.f_C[np.array([f for f in feats if f is not None])] @ kf.R_CtoS.T
    fc = f_C[tr.feat_idx[sel]] @ R_CtoS.T
    disp = np.degrees(np.arccos(np.clip(np.sum(fk * fc, 1), -1.0, 1.0)))
    return float(np.median(disp)), float(sel.sum()) / n_kf


def new_landmarks(smap: SlamMap, prev: Keyframe, cur: Keyframe, opts: TrackOptions,
                  focal: float) -> int:
    """Triangulate matches between the unassociated features of two keyframes."""
    free0 = np.flatnonzero(prev.landmark < 0)
    free1 = np.flatnonzero(cur.landmark < 0)
    if len(free0) == 0 or len(free1) == 0:
        return 0
    base = cur.p_CinS - prev.p_CinS
    if np.linalg.norm(base) < 1e-9:
        return 0
    t_hat = base / np.linalg.norm(base)
    f0 = prev.f_C[free0] @ prev.R_CtoS.T
    f1 = cur.f_C[free1] @ cur.R_CtoS.T
    n0 = np.cross(t_hat, f0)
    n0 /= np.maximum(np.linalg.norm(n0, axis=1, keepdims=True), 1e-12)
    band = math.sin(math.radians(opts.new_lm_band_deg))

    def epipolar(qi: np.ndarray, tj: np.ndarray) -> np.ndarray:
        return np.abs(np.sum(n0[qi] * f1[tj], axis=1)) < band

    m = match_gated(prev.desc[free0], f0, cur.desc[free1], f1,
                    math.radians(opts.new_lm_window_deg), opts.match, pair_mask=epipolar)
    if len(m) == 0:
        return 0
    i0, i1 = free0[m.i], free1[m.j]
    R_C1toC0, t = geo.relative_pose(prev.R_CtoS, prev.p_CinS, cur.R_CtoS, cur.p_CinS)
    thr = geo.pixel_threshold_to_error(opts.threshold_px, focal)
    tri = geo.triangulate_midpoint(prev.f_C[i0], cur.f_C[i1], R_C1toC0, t,
                                   opts.new_lm_min_parallax_deg, max_error=thr)
    added = 0
    with smap.lock:
        for k in np.flatnonzero(tri.valid):
            p_S = prev.R_CtoS @ tri.points_C0[k] + prev.p_CinS
            lm = smap.add_landmark(p_S, cur.desc[i1[k]])
            smap.associate(prev, int(i0[k]), lm.id)
            smap.associate(cur, int(i1[k]), lm.id)
            added += 1
    return added
