"""Generic, batched and adaptive RANSAC (thesis sec. 4.1.3, eq. 4.1-4.2).

Hypotheses are drawn and scored in batches of ``batch_size`` so that the model code stays
vectorised numpy. After each batch the number of iterations still needed is recomputed from the
best hypothesis' inlier ratio with eq. 4.2. Hypotheses are ranked by the MSAC cost
``sum(min(e_i, threshold))``, which breaks ties between equal inlier counts by their errors.
On top of it sit the two estimators with a rotation prior (Kneip et al. 2011):
:func:`ransac_relative_translation` and :func:`ransac_absolute_pose` (with a P3P fallback).
Both are also importable from :mod:`nanoflie.estimation.vislam.geometry`, which holds the
minimal solvers and the error functions they use.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from nanoflie.estimation.vislam import geometry as geo
from nanoflie.estimation.vislam.options import (
    AbsolutePoseOptions,
    RansacOptions,
    RelativeTranslationOptions,
)
from nanoflie.estimation.vislam.refine import refine_pose, refine_relative_pose

# (indices (H, s) into the candidate set) -> (models (M, ...), inlier masks (M, N), costs (M,))
ScoreFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]




def ransac_iterations(
    inlier_ratio: float,
    sample_size: int,
    confidence: float = 0.99,
    max_iter: int = 1000,
    rounding: Literal["ceil", "nearest"] = "ceil",
) -> int:
    """Hypotheses needed, eq. 4.2: ``N = log(1 - p) / log(1 - (1 - e)^s)``, capped to max_iter.

    ``inlier_ratio`` is ``1 - e``. "ceil" guarantees at least ``confidence``; "nearest" rounds
    as thesis Table 4.3 does. A ratio of 1 needs one hypothesis, a ratio of 0 needs max_iter.
    """
    if sample_size < 1:
        raise ValueError(f"sample_size must be >= 1, got {sample_size}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    w = min(max(float(inlier_ratio), 0.0), 1.0)
    good = w**sample_size
    if good >= 1.0:
        return 1
    if good <= 0.0:
        return int(max_iter)
    n = math.log(1.0 - confidence) / math.log1p(-good)
    n = math.ceil(n - 1e-9) if rounding == "ceil" else round(n)
    return int(min(max(n, 1), max_iter))


def sample_distinct(rng: np.random.Generator, n: int, sample_size: int, count: int) -> np.ndarray:
    """(count, sample_size) indices in [0, n), distinct within each row, uniformly drawn."""
    if n < sample_size:
        raise ValueError(f"cannot draw {sample_size} distinct indices from {n}")
    idx = np.empty((count, sample_size), dtype=np.intp)
    for k in range(sample_size):
        r = rng.integers(0, n - k, size=count)
        chosen = np.sort(idx[:, :k], axis=1)
        for m in range(k):  # map r to the r-th index not yet chosen
            r += r >= chosen[:, m]
        idx[:, k] = r
    return idx


@dataclass(frozen=True)
class RansacOutcome:
    """Best hypothesis of :func:`adaptive_ransac`; ``model`` is None when none was valid."""

    model: np.ndarray | None
    inlier_mask: np.ndarray
    cost: float
    n_iter: int


def adaptive_ransac(
    candidates: np.ndarray,
    n_points: int,
    sample_size: int,
    score: ScoreFn,
    rng: np.random.Generator,
    options: RansacOptions,
) -> RansacOutcome:
    """Draw minimal samples from ``candidates`` (global indices), keep the lowest-cost model.

    ``score`` receives (H, s) *global* indices and returns the valid models with their (M, N)
    inlier masks over all ``n_points`` and their costs. The inlier ratio of eq. 4.2 is taken
    over the candidates, from which the samples are drawn.
    """
    candidates = np.asarray(candidates, dtype=np.intp)
    best_model: np.ndarray | None = None
    best_mask = np.zeros(n_points, dtype=bool)
    best_cost = math.inf
    n_cand = candidates.size
    if n_cand < sample_size:
        return RansacOutcome(None, best_mask, best_cost, 0)
    needed = int(options.max_iter)
    n_iter = 0
    while n_iter < needed:
        h = min(int(options.batch_size), needed - n_iter)
        idx = candidates[sample_distinct(rng, n_cand, sample_size, h)]
        n_iter += h
        models, masks, costs = score(idx)
        if costs.size == 0:
            continue
        k = int(np.argmin(costs))
        if costs[k] < best_cost:
            best_cost = float(costs[k])
            best_model = models[k]
            best_mask = masks[k]
            ratio = np.count_nonzero(best_mask[candidates]) / n_cand
            needed = max(
                n_iter,
                ransac_iterations(ratio, sample_size, options.confidence, int(options.max_iter)),
            )
    return RansacOutcome(best_model, best_mask, best_cost, n_iter)


# --- relative translation with a known rotation -----------------------------------------------




@dataclass(frozen=True, slots=True)
class RelativeTranslationResult:
    """``t_C1inC0`` is a unit vector, None on failure; it goes with ``R_C1toC0``.

    ``R_C1toC0`` is the given prior unless ``refine_rotation`` refined it. Iterating yields
    ``(t_C1inC0, inlier_mask, n_iter)``.
    """

    t_C1inC0: np.ndarray | None
    inlier_mask: np.ndarray
    n_iter: int
    R_C1toC0: np.ndarray

    @property
    def ok(self) -> bool:
        return self.t_C1inC0 is not None

    def __iter__(self) -> Iterator[Any]:
        return iter((self.t_C1inC0, self.inlier_mask, self.n_iter))


def _score_translations(
    b0: np.ndarray, r1: np.ndarray, t: np.ndarray, threshold: float, informative: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sign-resolve hypotheses t (H, 3) by cheirality and return (t, masks, MSAC costs)."""
    err = geo.epipolar_errors_batch(b0, r1, t)
    close = err < threshold
    num0, num1, _ = geo.midpoint_depth_numerators(b0, r1, t)
    lowpar = ~informative[None, :]
    pos = close & (((num0 > 0) & (num1 > 0)) | lowpar)
    neg = close & (((num0 < 0) & (num1 < 0)) | lowpar)
    flip = np.count_nonzero(neg, axis=1) > np.count_nonzero(pos, axis=1)
    masks = np.where(flip[:, None], neg, pos)
    t = np.where(flip[:, None], -t, t)
    costs = np.sum(np.where(masks, err, threshold), axis=1)
    return t, masks, costs


def _parallax_setup(
    b0: np.ndarray, b1: np.ndarray, R: np.ndarray, sin_min: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rotated bearings r1, epipolar normals, their norms, and which pairs carry parallax."""
    r1 = b1 @ R.T
    n = geo.cross(b0, r1)
    norms = np.linalg.norm(n, axis=1)
    informative = (norms >= sin_min) & (np.sum(b0 * r1, axis=1) > -1.0 + 1e-9)
    return r1, n, norms, informative


def _refit_translation(
    b0: np.ndarray,
    b1: np.ndarray,
    r1: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    mask: np.ndarray,
    informative: np.ndarray,
    threshold: float,
    refine: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Local optimisation: re-fit t to the inliers by SVD and re-select, up to 4 times (or, with
    ``refine`` off, only re-select at ``threshold``)."""
    for _ in range(4 if refine else 0):
        t_ref = geo.relative_translation_2pt(b0[mask & informative], b1[mask & informative], R)
        if t_ref is None:
            break
        t_new, m_new, _ = _score_translations(b0, r1, t_ref[None], threshold, informative)
        if np.count_nonzero(m_new[0] & informative) < np.count_nonzero(mask & informative) // 2:
            break
        done = np.array_equal(m_new[0], mask)
        t, mask = t_new[0], m_new[0]
        if done:
            break
    if not refine:
        t_new, m_new, _ = _score_translations(b0, r1, t[None], threshold, informative)
        t, mask = t_new[0], m_new[0]
    return t, mask


def _refine_rotation(
    b0: np.ndarray,
    b1: np.ndarray,
    r1: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    mask: np.ndarray,
    informative: np.ndarray,
    threshold: float,
    loose: float,
    sin_min: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LM on R and t over the loose inliers; kept when it explains at least as many pairs.

    Returns ``(R, t, mask, informative)``, the inputs when the refinement is not kept.
    """
    sel = _widened_mask(b0, r1, t, loose, informative)
    huber = math.acos(max(1.0 - threshold, -1.0))
    ref = refine_relative_pose(b0[sel], b1[sel], R, t, huber=huber)
    if ref is not None:
        r1_n, _, _, inf_n = _parallax_setup(b0, b1, ref.R_C1toC0, sin_min)
        t_n, m_n, _ = _score_translations(b0, r1_n, ref.t_C1inC0[None], threshold, inf_n)
        if np.count_nonzero(m_n[0] & inf_n) >= np.count_nonzero(mask & informative):
            return ref.R_C1toC0, t_n[0], m_n[0], inf_n
    return R, t, mask, informative


def ransac_relative_translation(
    b0: np.ndarray,
    b1: np.ndarray,
    R_C1toC0: np.ndarray,
    threshold: float,
    rng: np.random.Generator,
    options: RelativeTranslationOptions | None = None,
) -> RelativeTranslationResult:
    """Robust t_C1inC0 from the two-point solver; ``threshold`` is in 1 - cos units.

    Samples come only from pairs with parallax >= ``min_parallax_deg``; an inlier must be
    close to its epipolar plane and, unless it lacks parallax, in front of both cameras.
    Fails (t None) with fewer than ``min_inliers`` informative inliers, e.g. on zero baseline.
    Hypotheses are scored at ``threshold`` widened by ``prior_error_deg``; the final inliers at
    ``threshold``, after the SVD re-fit and, with ``refine_rotation``, LM on R and t.
    """
    opt = options or RelativeTranslationOptions()
    b0, b1 = geo.check_pairs(b0, b1, "b0", "b1")
    R = geo.check_rotation(R_C1toC0, "R_C1toC0")
    empty = np.zeros(b0.shape[0], dtype=bool)
    sin_min = math.sin(math.radians(opt.min_parallax_deg))
    r1, n, norms, informative = _parallax_setup(b0, b1, R, sin_min)
    cand = np.flatnonzero(informative)
    if cand.size < max(2, opt.min_inliers):
        return RelativeTranslationResult(None, empty, 0, R)
    loose = _widen(threshold, opt.prior_error_deg)

    def score(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n1, n2 = n[idx[:, 0]], n[idx[:, 1]]
        d = geo.cross(n1, n2)
        dn = np.linalg.norm(d, axis=1)
        ok = dn > 1e-6 * norms[idx[:, 0]] * norms[idx[:, 1]]
        return _score_translations(b0, r1, d[ok] / dn[ok, None], loose, informative)

    out = adaptive_ransac(cand, b0.shape[0], 2, score, rng, opt.ransac)
    t, mask = out.model, out.inlier_mask
    if t is None:
        return RelativeTranslationResult(None, empty, out.n_iter, R)
    t, mask = _refit_translation(b0, b1, r1, R, t, mask, informative, threshold, opt.refine)
    if opt.refine_rotation:
        R, t, mask, informative = _refine_rotation(
            b0, b1, r1, R, t, mask, informative, threshold, loose, sin_min
        )
    if np.count_nonzero(mask & informative) < opt.min_inliers:
        return RelativeTranslationResult(None, empty, out.n_iter, R)
    return RelativeTranslationResult(t, mask, out.n_iter, R)


def _widen(threshold: float, deg: float) -> float:
    """The 1 - cos threshold of the cone widened by ``deg`` degrees."""
    alpha = math.acos(max(1.0 - threshold, -1.0)) + math.radians(deg)
    return 1.0 - math.cos(min(alpha, math.pi))


def _widened_mask(
    b0: np.ndarray, r1: np.ndarray, t: np.ndarray, loose: float, informative: np.ndarray
) -> np.ndarray:
    """Informative pairs within the loose threshold, in front (the LM's input)."""
    _, m, _ = _score_translations(b0, r1, t[None], loose, informative)
    return m[0] & informative


# --- absolute pose with a rotation prior, P3P fallback ------------------------------------------




class AbsolutePoseResult(NamedTuple):
    """``R_CtoW`` and ``p_CinW`` are None on failure; ``used_p3p`` tells the winner."""

    R_CtoW: np.ndarray | None
    p_CinW: np.ndarray | None
    inlier_mask: np.ndarray
    n_iter: int
    used_p3p: bool

    @property
    def ok(self) -> bool:
        return self.R_CtoW is not None


def _pose_errors_batch(
    b_C: np.ndarray, p_W: np.ndarray, R: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """Errors (M, N) of poses R (M, 3, 3) or (3, 3), p (M, 3)."""
    x = p_W[None] - p[:, None, :]
    x = x @ R if R.ndim == 2 else np.einsum("mnk,mkj->mnj", x, R)
    dot = np.einsum("mnk,nk->mn", x, b_C)
    return np.clip(1.0 - dot / np.maximum(np.linalg.norm(x, axis=2), geo.TINY), 0.0, 2.0)


def _polish(
    b_C: np.ndarray,
    p_W: np.ndarray,
    R: np.ndarray,
    p: np.ndarray,
    mask: np.ndarray,
    threshold: float,
    opt: AbsolutePoseOptions,
    refit_position: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Re-fit on the hypothesis' inliers, then re-select inliers at ``threshold``.

    The first round re-fits the position with R (two-point) and/or runs LM (Huber at the
    threshold angle); later rounds repeat LM while the tight inlier set grows.
    """
    huber = math.acos(max(1.0 - threshold, -1.0))
    best: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    for k in range(3):
        R_new, p_new = R, p
        if refit_position and k == 0:
            c = geo.absolute_pose_2pt(b_C[mask], p_W[mask], R)
            if c is not None:
                p_new = c
        if opt.refine:
            ref = refine_pose(
                b_C[mask], p_W[mask], R_new, p_new, opt.refine_iterations, huber=huber
            )
            if ref is not None:
                R_new, p_new = ref.R_CtoW, ref.p_CinW
        m_new = _pose_errors_batch(b_C, p_W, R_new, p_new[None])[0] < threshold
        if best is not None and np.count_nonzero(m_new) <= np.count_nonzero(best[2]):
            break
        best = (R_new, p_new, m_new)
        R, p, mask = best
        if not opt.refine:
            break
    assert best is not None
    return best


def _two_point_scorer(
    b_C: np.ndarray, p_W: np.ndarray, R_prior: np.ndarray, usable: np.ndarray, loose: float
) -> ScoreFn:
    """Scores pairs of bearings by the camera centre their rays give with the rotation prior."""
    d = b_C @ R_prior.T

    def score2(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d1, d2, p1, p2 = d[idx[:, 0]], d[idx[:, 1]], p_W[idx[:, 0]], p_W[idx[:, 1]]
        w = p1 - p2
        cd = np.sum(d1 * d2, axis=1)
        den = 1.0 - cd * cd
        ok = den > 1e-10
        den = np.where(ok, den, 1.0)
        dw1, dw2 = np.sum(d1 * w, axis=1), np.sum(d2 * w, axis=1)
        s, u = (dw1 - cd * dw2) / den, (cd * dw1 - dw2) / den
        scale = np.maximum(np.linalg.norm(w, axis=1), geo.TINY)
        ok &= (s > 1e-9 * scale) & (u > 1e-9 * scale)
        c = 0.5 * ((p1 - s[:, None] * d1) + (p2 - u[:, None] * d2))[ok]
        err = _pose_errors_batch(b_C, p_W, R_prior, c)
        masks = (err < loose) & usable[None]
        return c, masks, np.sum(np.where(masks, err, loose), axis=1)

    return score2


def _p3p_scorer(b_C: np.ndarray, p_W: np.ndarray, usable: np.ndarray, threshold: float) -> ScoreFn:
    """Scores triples by their P3P poses; a model is ``[R_CtoW (9), p_CinW (3)]``."""
    n = b_C.shape[0]

    def score3(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sols = [s for row in idx for s in geo.p3p(b_C[row], p_W[row])]
        if not sols:
            return np.zeros((0, 12)), np.zeros((0, n), dtype=bool), np.zeros(0)
        Rs = np.stack([s[0] for s in sols])
        ps = np.stack([s[1] for s in sols])
        err = _pose_errors_batch(b_C, p_W, Rs, ps)
        masks = (err < threshold) & usable[None]
        models = np.concatenate([Rs.reshape(-1, 9), ps], axis=1)
        return models, masks, np.sum(np.where(masks, err, threshold), axis=1)

    return score3


def ransac_absolute_pose(
    b_C: np.ndarray,
    p_W: np.ndarray,
    R_prior: np.ndarray,
    threshold: float,
    rng: np.random.Generator,
    options: AbsolutePoseOptions | None = None,
) -> AbsolutePoseResult:
    """Robust camera pose in W from bearings b_C and landmarks p_W; ``threshold`` in 1 - cos.

    First the two-point solver with the rotation prior ``R_prior`` (R_CtoW, e.g. from the IMU),
    scored with the threshold widened by ``prior_error_deg``, then LM on its inliers and
    re-selection at ``threshold``; if that explains fewer than ``min_inliers`` or
    ``min_inlier_ratio`` of the pairs, P3P on
    samples with bearing z > ``p3p_min_z`` (every pair is still scored), and the pose with more
    inliers wins. Inliers are then refined (LM). Fails with fewer than ``min_inliers``.
    """
    opt = options or AbsolutePoseOptions()
    b_C, p_W = geo.check_pairs(b_C, p_W, "b_C", "p_W")
    R_prior = geo.check_rotation(R_prior, "R_prior")
    n = b_C.shape[0]
    usable = np.all(np.isfinite(p_W), axis=1) & np.all(np.isfinite(b_C), axis=1)
    loose = _widen(threshold, opt.prior_error_deg)
    score2 = _two_point_scorer(b_C, p_W, R_prior, usable, loose)
    out = adaptive_ransac(np.flatnonzero(usable), n, 2, score2, rng, opt.ransac)
    n_iter = out.n_iter
    best: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    if out.model is not None:
        best = _polish(b_C, p_W, R_prior, out.model, out.inlier_mask, threshold, opt, True)
    used_p3p = False
    enough = max(opt.min_inliers, math.ceil(opt.min_inlier_ratio * n))
    if opt.p3p_fallback and (best is None or np.count_nonzero(best[2]) < enough):
        cand = np.flatnonzero(usable & (b_C[:, 2] > opt.p3p_min_z))
        score3 = _p3p_scorer(b_C, p_W, usable, threshold)
        out3 = adaptive_ransac(cand, n, 3, score3, rng, opt.p3p_ransac)
        n_iter += out3.n_iter
        if out3.model is not None:
            R3, p3 = out3.model[:9].reshape(3, 3), out3.model[9:]
            cand3 = _polish(b_C, p_W, R3, p3, out3.inlier_mask, threshold, opt, False)
            if best is None or np.count_nonzero(cand3[2]) > np.count_nonzero(best[2]):
                best, used_p3p = cand3, True
    if best is None or np.count_nonzero(best[2]) < opt.min_inliers:
        return AbsolutePoseResult(None, None, np.zeros(n, dtype=bool), n_iter, used_p3p)
    return AbsolutePoseResult(best[0], best[1], best[2], n_iter, used_p3p)
