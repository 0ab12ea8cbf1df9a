"""The first map of a segment: two keyframes and their triangulated points, then a two-view BA.

* :func:`add_first_map` puts the initialiser's result (tracker.InitResult) into the map at the
  scale ``s``: the reference camera at the origin of S, the second at ``s`` times the unit
  baseline, turned by the result's relative rotation (the prior's or the images').
* :func:`refine_first_map`: two-view bundle adjustment (second pose free), then the scale
  again on its result. A rotation from an IMU is only good to a fraction of a degree, which
  biases the first triangulation's depths; the refined baseline direction and depths give the
  scale.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nanoflie.estimation.vislam.alignment import ScaleResult, map_scale
from nanoflie.estimation.vislam.map import Keyframe, SlamMap
from nanoflie.estimation.vislam.optimiser import build_problem, merge, solve


def add_first_map(m: SlamMap, res, s: float) -> tuple[Keyframe, Keyframe, int]:
    """(first keyframe, second keyframe, points added) of an InitResult at scale ``s``."""
    c0 = np.zeros(3)
    c1 = s * res.t_unit_S
    with m.lock:
        kf0 = m.add_keyframe(res.ref.t, res.ref.R_CtoS, c0, res.ref.feats.uv,
                             res.ref.feats.f_C, res.ref.feats.desc)
        kf1 = m.add_keyframe(res.cur.t, res.ref.R_CtoS @ res.R_C1toC0, c1, res.cur.feats.uv,
                             res.cur.feats.f_C, res.cur.feats.desc)
        X = c0 + (s * res.points_ref_C) @ res.ref.R_CtoS.T
        for k in range(len(X)):
            lm = m.add_landmark(X[k], res.cur.feats.desc[res.i_cur[k]])
            m.associate(kf0, int(res.i_ref[k]), lm.id)
            m.associate(kf1, int(res.i_cur[k]), lm.id)
    return kf0, kf1, len(X)


def refine_first_map(m: SlamMap, kf0: Keyframe, kf1: Keyframe, o,
                     dz: float | None) -> tuple[np.ndarray, ScaleResult | None]:
    """(second camera's position, the scale again or None) after the two-view BA;
    ``o`` is the SlamOptions."""
    if not o.optimiser.enabled or o.optimiser.init_iterations == 0:
        return kf1.p_CinS, None
    opts = dataclasses.replace(o.optimiser, fixed_keyframes=1,
                               max_nfev=o.optimiser.init_iterations)
    prob = build_problem(m, opts)
    if prob is None:
        return kf1.p_CinS, None
    merge(m, solve(prob, opts), o.map.cull_max_error_deg)
    with m.lock:
        base = m.keyframes[kf1.id].p_CinS - m.keyframes[kf0.id].p_CinS
        length = float(np.linalg.norm(base))
        if length <= 0:
            return kf1.p_CinS, None
        pts = np.array([lm.p_inS for lm in m.landmarks.values()])
        depths = np.linalg.norm(pts - m.keyframes[kf0.id].p_CinS, axis=1) / length
        scale = map_scale(o.scale, base / length, depths, dz)
        k = scale.scale / length
        origin = m.keyframes[kf0.id].p_CinS.copy()
        for kf in (m.keyframes[kf0.id], m.keyframes[kf1.id]):
            kf.p_CinS = origin + k * (kf.p_CinS - origin)
        for lm in m.landmarks.values():
            lm.p_inS = origin + k * (lm.p_inS - origin)
        return m.keyframes[kf1.id].p_CinS.copy(), scale
