"""VI-SLAM geometry: bearing errors, two-point solvers, triangulation, RANSAC and P3P."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nanoflie.core.geometry.camera_models import pal_fisheye_default
from nanoflie.estimation.vislam import geometry as g
from nanoflie.estimation.vislam import ransac, refine
from nanoflie.estimation.vislam.options import (
    AbsolutePoseOptions,
    RansacOptions,
    RelativeTranslationOptions,
)
from nanoflie.estimation.vislam.ransac import adaptive_ransac, sample_distinct

pytestmark = pytest.mark.unit

SEEDS = st.integers(0, 2**32 - 1)
FAST = settings(max_examples=40, deadline=None)

# Thesis Table 4.3: N for p = 0.99, rows s = 1..8, columns e = 0.2..0.8.
TABLE_4_3 = {
    1: [3, 4, 5, 7, 9, 13, 21],
    2: [5, 7, 10, 16, 26, 49, 113],
    3: [6, 11, 19, 34, 70, 168, 573],
    4: [9, 17, 33, 71, 178, 566, 2876],
    5: [12, 25, 57, 145, 447, 1893, 14389],
    6: [15, 37, 96, 292, 1122, 6315, 71953],
    7: [20, 54, 162, 587, 2808, 21055, 359777],
    8: [25, 78, 272, 1177, 7025, 70188, 1798892],
}
OUTLIER_FRACTIONS = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_rotation(rng: np.random.Generator, max_angle: float = math.pi) -> np.ndarray:
    axis = unit(rng.normal(size=3))
    return g.so3_exp(axis * rng.uniform(0.0, max_angle))


def relative_scene(rng: np.random.Generator, n: int, baseline: float = 0.5):
    """Camera 1 at t (in camera 0), rotated by R_C1toC0; points 1-6 m in front of camera 0."""
    R = random_rotation(rng, 0.4)
    t = unit(rng.normal(size=3)) * baseline
    X0 = np.zeros((0, 3))
    while X0.shape[0] < n:  # keep points in front of both cameras
        X = rng.uniform([-2.0, -2.0, 1.0], [2.0, 2.0, 6.0], (n, 3))
        X0 = np.concatenate([X0, X[((X - t) @ R)[:, 2] > 0.2]])[:n]
    X1 = (X0 - t) @ R  # R^T (X0 - t)
    return unit(X0), unit(X1), R, t, X0


def absolute_scene(rng: np.random.Generator, n: int):
    """A camera at p_CinW with R_CtoW, landmarks 1-6 m ahead of it (all z > 0)."""
    R_CtoW = random_rotation(rng)
    p = rng.normal(size=3)
    x_C = rng.uniform([-2.0, -2.0, 1.0], [2.0, 2.0, 6.0], (n, 3))
    p_W = x_C @ R_CtoW.T + p
    return unit(x_C), p_W, R_CtoW, p


def with_outliers(b: np.ndarray, frac: float, rng: np.random.Generator):
    b = b.copy()
    out = rng.random(b.shape[0]) < frac
    b[out] = unit(rng.normal(size=(int(out.sum()), 3)))
    return b, out


def add_noise(b: np.ndarray, sigma_rad: float, rng: np.random.Generator) -> np.ndarray:
    return unit(b + rng.normal(scale=sigma_rad, size=b.shape))


# --- errors, thresholds, disparity -----------------------------------------------------------


@given(st.floats(0.0, math.pi), SEEDS)
@FAST
def test_angular_error_is_one_minus_cos(angle: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = unit(rng.normal(size=3))
    perp = unit(np.cross(a, unit(rng.normal(size=3))))
    b = math.cos(angle) * a + math.sin(angle) * perp
    assert g.angular_error(a[None], b[None])[0] == pytest.approx(1.0 - math.cos(angle), abs=1e-12)


def test_angular_error_known_values_and_thresholds() -> None:
    e = np.eye(3)
    assert g.angular_error(e, e).tolist() == [0.0, 0.0, 0.0]
    assert g.angular_error(e[:1], e[1:2])[0] == pytest.approx(1.0)
    assert g.angular_error(e[:1], -e[:1])[0] == pytest.approx(2.0)
    assert g.angle_threshold_to_error(60.0) == pytest.approx(0.5)
    assert g.pixel_threshold_to_error(2.0, 300.0) == pytest.approx(
        1.0 - math.cos(math.atan(2.0 / 300.0))
    )
    thr = g.angle_threshold_to_error(1.0)
    inside = np.array([[math.sin(math.radians(0.99)), 0.0, math.cos(math.radians(0.99))]])
    outside = np.array([[math.sin(math.radians(1.01)), 0.0, math.cos(math.radians(1.01))]])
    assert g.angular_error(inside, e[2:3])[0] < thr < g.angular_error(outside, e[2:3])[0]


@given(SEEDS)
@FAST
def test_angular_disparity_uses_unrotated_bearings(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, 1.0)
    b0 = unit(rng.normal(size=(20, 3)))
    b1 = b0 @ R  # pure rotation: R b1 == b0
    assert np.max(g.angular_disparity(b0, b1, R)) < 1e-6
    ang = math.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert np.max(g.angular_disparity(b0, b1, np.eye(3))) <= ang + 1e-6
    b1_tilted = g.so3_exp(np.array([0.0, math.radians(7.0), 0.0])) @ np.array([0.0, 0.0, 1.0])
    d = g.angular_disparity(np.array([[0.0, 0.0, 1.0]]), (R.T @ b1_tilted)[None], R)
    assert d[0] == pytest.approx(7.0, abs=1e-9)


# --- RANSAC iteration counts and sampling ----------------------------------------------------


def test_ransac_iterations_reproduce_table_4_3() -> None:
    for s, row in TABLE_4_3.items():
        for e, expected in zip(OUTLIER_FRACTIONS, row, strict=True):
            n = ransac.ransac_iterations(1 - e, s, 0.99, 10**8, rounding="nearest")
            assert n == expected, (s, e)
            ceil = ransac.ransac_iterations(1 - e, s, 0.99, 10**8)
            assert ceil in (expected, expected + 1)
            w = (1 - e) ** s
            assert 1 - (1 - w) ** ceil >= 0.99 > 1 - (1 - w) ** (ceil - 1)


def test_ransac_iterations_edges() -> None:
    assert ransac.ransac_iterations(1.0, 2) == 1
    assert ransac.ransac_iterations(0.0, 2, max_iter=123) == 123
    assert ransac.ransac_iterations(0.05, 3, max_iter=500) == 500
    assert ransac.ransac_iterations(0.5, 2) == 17
    with pytest.raises(ValueError, match="sample_size"):
        ransac.ransac_iterations(0.5, 0)
    with pytest.raises(ValueError, match="confidence"):
        ransac.ransac_iterations(0.5, 2, confidence=1.0)


def test_sample_distinct_rows_are_distinct_and_uniform() -> None:
    rng = np.random.default_rng(7)
    idx = sample_distinct(rng, 5, 3, 30000)
    assert idx.min() >= 0 and idx.max() < 5
    assert np.all(np.diff(np.sort(idx, axis=1), axis=1) > 0)
    counts = np.bincount(idx.ravel(), minlength=5) / idx.size
    assert np.allclose(counts, 0.2, atol=0.01)
    with pytest.raises(ValueError):
        sample_distinct(rng, 2, 3, 1)


def test_adaptive_ransac_stops_early_on_clean_data() -> None:
    def score(idx: np.ndarray):
        return np.zeros((idx.shape[0], 1)), np.ones((idx.shape[0], 10), bool), np.zeros(len(idx))

    out = adaptive_ransac(
        np.arange(10), 10, 2, score, np.random.default_rng(0), RansacOptions(batch_size=1)
    )
    assert out.n_iter == 1 and out.inlier_mask.all()
    none = adaptive_ransac(np.arange(1), 10, 2, score, np.random.default_rng(0), RansacOptions())
    assert none.model is None and none.n_iter == 0


# --- relative translation ----------------------------------------------------------------------


@given(SEEDS)
@FAST
def test_relative_translation_2pt_is_exact(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b0, b1, R, t, _ = relative_scene(rng, 30)
    n = np.cross(b0[:2], b1[:2] @ R.T)
    assume(np.linalg.norm(np.cross(n[0], n[1])) > 1e-2 * np.prod(np.linalg.norm(n, axis=1)))
    for k in (2, 30):
        est = g.relative_translation_2pt(b0[:k], b1[:k], R)
        assert est is not None
        assert np.linalg.norm(est - unit(t)) < 1e-9
        assert g.relative_translation_errors(b0[:k], b1[:k], R, est).max() < 1e-12


@given(SEEDS)
@FAST
def test_relative_translation_sign_follows_cheirality(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b0, b1, R, t, _ = relative_scene(rng, 10)
    est = g.relative_translation_2pt(b0, b1, R)
    assert est is not None and est @ t > 0
    assert g.triangulate_midpoint(b0, b1, R, est, min_parallax_deg=0.0).valid.all()
    assert not g.triangulate_midpoint(b0, b1, R, -est, min_parallax_deg=0.0).valid.any()
    swapped = g.relative_translation_2pt(b1, b0, R.T)  # camera 0 seen from camera 1
    assert swapped is not None and np.linalg.norm(swapped + unit(t) @ R) < 1e-9


def test_relative_translation_degenerate_cases_fail() -> None:
    rng = np.random.default_rng(3)
    R = random_rotation(rng, 0.3)
    X0 = rng.uniform([-2, -2, 1], [2, 2, 6], (10, 3))
    zero = g.relative_translation_2pt(unit(X0), unit(X0 @ R), R)  # zero baseline
    assert zero is None
    t = np.array([0.0, 0.0, 1.0])
    on_line = np.outer(np.linspace(2.0, 5.0, 6), t) + [0.0, 0.0, 0.0]  # along the baseline
    assert g.relative_translation_2pt(unit(on_line), unit((on_line - t) @ R), R) is None
    b0, b1 = unit(X0[:1]), unit((X0[:1] - t) @ R)
    assert g.relative_translation_2pt(np.repeat(b0, 2, 0), np.repeat(b1, 2, 0), R) is None
    assert g.relative_translation_2pt(b0, b1, R) is None  # one pair
    with pytest.raises(ValueError, match="b1"):
        g.relative_translation_2pt(unit(X0), unit(X0[:5]), R)
    with pytest.raises(ValueError, match="R_C1toC0"):
        g.relative_translation_2pt(unit(X0), unit(X0), np.eye(2))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ransac_relative_translation_with_half_outliers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b0, b1, R, t, _ = relative_scene(rng, 200)
    b1_noisy = add_noise(b1, 1e-3, rng)
    b1_bad, out = with_outliers(b1_noisy, 0.5, rng)
    thr = g.angle_threshold_to_error(0.3)
    res = ransac.ransac_relative_translation(b0, b1_bad, R, thr, np.random.default_rng(seed + 100))
    assert res.ok
    err_deg = math.degrees(math.acos(min(1.0, float(res.t_C1inC0 @ unit(t)))))
    assert err_deg < 3.0
    assert res.inlier_mask[~out].mean() > 0.9
    assert res.inlier_mask[out].mean() < 0.15
    again = ransac.ransac_relative_translation(
        b0, b1_bad, R, thr, np.random.default_rng(seed + 100)
    )
    assert np.array_equal(again.t_C1inC0, res.t_C1inC0) and again.n_iter == res.n_iter
    clean = ransac.ransac_relative_translation(b0, b1, R, thr, np.random.default_rng(seed))
    assert clean.ok and np.linalg.norm(clean.t_C1inC0 - unit(t)) < 1e-9
    assert clean.n_iter == RansacOptions().batch_size  # one batch suffices without outliers
    one = RelativeTranslationOptions(ransac=RansacOptions(batch_size=1))
    adaptive = ransac.ransac_relative_translation(b0, b1_bad, R, thr, rng, one)
    assert 8 <= adaptive.n_iter <= 40  # eq. 4.2 with s = 2 and about half inliers: 17


def test_ransac_relative_translation_fails_on_zero_baseline() -> None:
    rng = np.random.default_rng(11)
    R = random_rotation(rng, 0.3)
    X0 = rng.uniform([-2, -2, 1], [2, 2, 6], (200, 3))
    b0, b1 = unit(X0), add_noise(unit(X0 @ R), 1e-3, rng)
    res = ransac.ransac_relative_translation(b0, b1, R, g.angle_threshold_to_error(0.3), rng)
    assert not res.ok and res.t_C1inC0 is None and not res.inlier_mask.any()
    t, mask, n_iter = res
    assert t is None and n_iter == 0
    few = ransac.ransac_relative_translation(b0[:1], b1[:1], R, 1e-4, rng)
    assert not few.ok
    opts = RelativeTranslationOptions(min_inliers=300)
    b0s, b1s, Rs, _, _ = relative_scene(np.random.default_rng(5), 200)
    assert not ransac.ransac_relative_translation(b0s, b1s, Rs, 1e-4, rng, opts).ok


@given(SEEDS)
@FAST
def test_refine_relative_pose_converges_to_the_exact_pose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b0, b1, R, t, _ = relative_scene(rng, 40)
    R0 = g.so3_exp(unit(rng.normal(size=3)) * math.radians(1.0)) @ R
    t0 = unit(unit(t) + 0.05 * rng.normal(size=3))
    ref = refine.refine_relative_pose(b0, b1, R0, t0, iterations=20)
    assert ref is not None
    assert np.abs(ref.R_C1toC0 - R).max() < 1e-9 and np.linalg.norm(ref.t_C1inC0 - unit(t)) < 1e-9


def test_refine_relative_pose_fails_on_zero_baseline_and_few_pairs() -> None:
    rng = np.random.default_rng(12)
    R = random_rotation(rng, 0.3)
    b0 = unit(rng.uniform([-2, -2, 1], [2, 2, 6], (30, 3)))
    assert refine.refine_relative_pose(b0, b0 @ R, R, np.array([1.0, 0.0, 0.0])) is None
    b0s, b1s, Rs, ts, _ = relative_scene(rng, 4)
    assert refine.refine_relative_pose(b0s, b1s, Rs, ts) is None


def test_ransac_relative_translation_refines_a_bad_rotation_prior() -> None:
    rng = np.random.default_rng(31)
    b0, b1, R, t, _ = relative_scene(rng, 200)
    b1_bad, out = with_outliers(add_noise(b1, 5e-4, rng), 0.3, rng)
    R_prior = g.so3_exp(unit(rng.normal(size=3)) * math.radians(1.5)) @ R
    thr = g.angle_threshold_to_error(0.2)
    plain = ransac.ransac_relative_translation(b0, b1_bad, R_prior, thr, np.random.default_rng(0))
    opts = RelativeTranslationOptions(refine_rotation=True, prior_error_deg=2.0)
    fixed = ransac.ransac_relative_translation(
        b0, b1_bad, R_prior, thr, np.random.default_rng(0), opts
    )
    assert fixed.ok and np.array_equal(plain.R_C1toC0, R_prior)

    def t_err(res: object) -> float:
        return math.degrees(math.acos(min(1.0, float(res.t_C1inC0 @ unit(t)))))

    rot_err = math.degrees(math.acos(min(1.0, (np.trace(fixed.R_C1toC0.T @ R) - 1.0) / 2.0)))
    assert rot_err < 0.3 and t_err(fixed) < 1.0
    assert not plain.ok or t_err(plain) > 2.0 * t_err(fixed)
    assert fixed.inlier_mask[~out].mean() > 0.9 and fixed.inlier_mask[out].mean() < 0.1
    t_f, mask_f, n_f = fixed
    assert t_f is fixed.t_C1inC0 and mask_f is fixed.inlier_mask and n_f == fixed.n_iter


# --- triangulation -----------------------------------------------------------------------------


@given(SEEDS)
@FAST
def test_triangulate_midpoint_is_exact_and_checks_parallax(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b0, b1, R, t, X0 = relative_scene(rng, 20)
    tri = g.triangulate_midpoint(b0, b1, R, t, min_parallax_deg=0.0)
    assert tri.valid.all()
    assert np.max(np.abs(tri.points_C0 - X0)) < 1e-9 * np.max(np.abs(X0))
    par = g.angular_disparity(b0, b1, R)
    gate = float(np.median(par))
    checked = g.triangulate_midpoint(b0, b1, R, t, min_parallax_deg=gate)
    assert np.array_equal(checked.valid, par >= gate)
    assert np.isnan(checked.points_C0[~checked.valid]).all()


def test_triangulate_midpoint_degenerate_cases() -> None:
    rng = np.random.default_rng(4)
    b0, b1, R, t, X0 = relative_scene(rng, 10)
    zero = g.triangulate_midpoint(b0, b0 @ R, R, np.zeros(3))
    assert not zero.valid.any() and np.isnan(zero.points_C0).all()
    behind = g.triangulate_midpoint(-b0, -b1, R, t, min_parallax_deg=0.0)
    assert not behind.valid.any()
    at_centre = np.zeros((1, 3))  # a point at camera 0's centre
    b1c = unit((at_centre - t) @ R)
    assert not g.triangulate_midpoint(b0[:1], b1c, R, t, min_parallax_deg=0.0).valid.any()
    swapped = b1.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    gated = g.triangulate_midpoint(b0, swapped, R, t, 0.0, max_error=1e-6)
    assert not gated.valid[:2].any() and gated.valid[2:].all()


# --- absolute pose -----------------------------------------------------------------------------


@given(SEEDS)
@FAST
def test_absolute_pose_2pt_is_exact(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 20)
    assume(g.angular_disparity(b_C[:1], b_C[1:2], np.eye(3))[0] > 1.0)
    for k in (2, 20):
        est = g.absolute_pose_2pt(b_C[:k], p_W[:k], R_CtoW)
        assert est is not None and np.linalg.norm(est - p) < 1e-9
    assert g.absolute_pose_errors(b_C, p_W, R_CtoW, p).max() < 1e-12


def test_absolute_pose_2pt_degenerate_cases_fail() -> None:
    b_C, p_W, R, p = absolute_scene(np.random.default_rng(8), 5)
    same_ray = np.stack([p_W[0], p + 2.0 * (p_W[0] - p)])  # collinear with the camera
    assert g.absolute_pose_2pt(np.repeat(b_C[:1], 2, 0), same_ray, R) is None
    at_centre = np.stack([p, p_W[1]])
    assert g.absolute_pose_2pt(b_C[:2], at_centre, R) is None
    assert g.absolute_pose_2pt(-b_C[:2], p_W[:2], R) is None  # behind the camera
    assert g.absolute_pose_2pt(b_C[:1], p_W[:1], R) is None
    with pytest.raises(ValueError, match="p_W"):
        g.absolute_pose_2pt(b_C, p_W[:, :2], R)


@given(SEEDS)
@FAST
def test_p3p_contains_the_true_pose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 3)
    area = np.linalg.norm(np.cross(p_W[1] - p_W[0], p_W[2] - p_W[0]))
    assume(area > 0.2)
    sols = g.p3p(b_C, p_W)
    assert 1 <= len(sols) <= 4
    best = min(np.abs(Rs - R_CtoW).max() + np.abs(ps - p).max() for Rs, ps in sols)
    assert best < 1e-6


def test_p3p_refuses_collinear_and_backward_samples() -> None:
    b_C, p_W, _, p = absolute_scene(np.random.default_rng(9), 3)
    line = p_W[0] + np.outer([0.0, 1.0, 2.0], p_W[1] - p_W[0])
    assert g.p3p(b_C, line) == []
    b_back = b_C.copy()
    b_back[0] = [0.0, 1.0, 0.0]
    assert g.p3p(b_back, p_W) == []


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ransac_absolute_pose_with_half_outliers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 200)
    b_bad, out = with_outliers(b_C, 0.5, rng)
    thr = g.angle_threshold_to_error(0.3)
    res = ransac.ransac_absolute_pose(b_bad, p_W, R_CtoW, thr, np.random.default_rng(seed))
    assert res.ok and not res.used_p3p
    assert np.linalg.norm(res.p_CinW - p) < 1e-9 and np.abs(res.R_CtoW - R_CtoW).max() < 1e-9
    assert np.array_equal(res.inlier_mask, ~out)
    noisy = add_noise(b_bad, 1e-3, rng)
    noisy[out] = b_bad[out]
    R_drift = g.so3_exp(np.radians([1.0, -1.0, 2.0])) @ R_CtoW  # a drifting IMU prior
    res_n = ransac.ransac_absolute_pose(noisy, p_W, R_drift, thr, np.random.default_rng(seed))
    assert res_n.ok and np.linalg.norm(res_n.p_CinW - p) < 0.03
    assert np.abs(res_n.R_CtoW - R_CtoW).max() < np.abs(R_drift - R_CtoW).max() / 3
    assert res_n.inlier_mask[~out].mean() > 0.9 and res_n.inlier_mask[out].mean() < 0.1


def test_ransac_absolute_pose_falls_back_to_p3p_on_a_bad_prior() -> None:
    rng = np.random.default_rng(21)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 150)
    # a wide fisheye: push 20 landmarks beside and behind the camera (bearing z <= 0)
    side = rng.uniform([-3.0, -3.0, -2.0], [3.0, 3.0, 0.0], (20, 3))
    b_C = np.concatenate([b_C, unit(side)])
    p_W = np.concatenate([p_W, side @ R_CtoW.T + p])
    b_bad, out = with_outliers(b_C, 0.4, rng)
    R_bad = g.so3_exp(np.radians([0.0, 90.0, 0.0])) @ R_CtoW
    thr = g.angle_threshold_to_error(0.3)
    no_fb = AbsolutePoseOptions(p3p_fallback=False)
    assert not ransac.ransac_absolute_pose(b_bad, p_W, R_bad, thr, rng, no_fb).ok
    res = ransac.ransac_absolute_pose(b_bad, p_W, R_bad, thr, np.random.default_rng(1))
    assert res.ok and res.used_p3p
    assert np.linalg.norm(res.p_CinW - p) < 1e-6 and np.abs(res.R_CtoW - R_CtoW).max() < 1e-6
    assert np.array_equal(res.inlier_mask, ~out)  # the z <= 0 inliers are scored too
    R_out, p_out, mask, n_iter, used = res
    assert used and n_iter > 0 and mask[-20:][~out[-20:]].all()


def test_ransac_absolute_pose_fails_without_support() -> None:
    rng = np.random.default_rng(2)
    b_C, p_W, R, _ = absolute_scene(rng, 40)
    junk = unit(rng.normal(size=b_C.shape))
    res = ransac.ransac_absolute_pose(junk, p_W, R, g.angle_threshold_to_error(0.2), rng)
    assert not res.ok and res.R_CtoW is None and res.p_CinW is None and not res.inlier_mask.any()
    assert not ransac.ransac_absolute_pose(b_C[:1], p_W[:1], R, 1e-4, rng).ok


# --- refinement --------------------------------------------------------------------------------


@given(SEEDS)
@FAST
def test_refine_pose_converges_to_the_exact_pose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 30)
    R0 = g.so3_exp(rng.normal(scale=0.05, size=3)) @ R_CtoW
    p0 = p + rng.normal(scale=0.1, size=3)
    ref = refine.refine_pose(b_C, p_W, R0, p0, iterations=20)
    assert ref is not None
    assert np.abs(ref.R_CtoW - R_CtoW).max() < 1e-9 and np.linalg.norm(ref.p_CinW - p) < 1e-9
    assert np.allclose(ref.R_CtoW @ ref.R_CtoW.T, np.eye(3), atol=1e-12)


def test_refine_pose_huber_resists_outliers_and_fails_when_underdetermined() -> None:
    rng = np.random.default_rng(6)
    b_C, p_W, R_CtoW, p = absolute_scene(rng, 60)
    b_bad, out = with_outliers(add_noise(b_C, 1e-3, rng), 0.15, rng)
    plain = refine.refine_pose(b_bad, p_W, R_CtoW, p, iterations=20)
    robust = refine.refine_pose(b_bad, p_W, R_CtoW, p, iterations=20, huber=3e-3)
    assert plain is not None and robust is not None
    assert np.linalg.norm(robust.p_CinW - p) < 0.5 * np.linalg.norm(plain.p_CinW - p)
    noisy = add_noise(b_C, 1e-3, rng)
    lm = refine.refine_pose(noisy, p_W, R_CtoW, p + 0.05, iterations=20)
    ref_scipy = refine.refine_pose(noisy, p_W, R_CtoW, p + 0.05, iterations=20, method="scipy")
    assert lm is not None and ref_scipy is not None  # the same least-squares minimum
    assert np.linalg.norm(ref_scipy.p_CinW - lm.p_CinW) < 1e-6
    assert np.abs(ref_scipy.R_CtoW - lm.R_CtoW).max() < 1e-6
    assert refine.refine_pose(b_C[:2], p_W[:2], R_CtoW, p) is None
    at_centre = np.repeat(p[None], 5, 0)
    assert refine.refine_pose(b_C[:5], at_centre, R_CtoW, p) is None


# --- the thesis lens, end to end ---------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_pal_fisheye_pixels_with_noise_and_outliers(seed: int) -> None:
    """Pixels of the PAL fisheye, 0.7 px noise, 30 % outliers, 2 px threshold (eq. 4.18)."""
    cam = pal_fisheye_default()
    rng = np.random.default_rng(seed)
    size = np.array([cam.width - 1.0, cam.height - 1.0])
    uv0 = rng.uniform(0.0, 1.0, (600, 2)) * size
    X0 = cam.unproject(uv0) * rng.uniform(1.0, 5.0, (600, 1))
    R = g.so3_exp(np.radians([3.0, -5.0, 2.0]))
    t = np.array([0.25, -0.1, 0.15])
    uv1, ok = cam.project((X0 - t) @ R)
    keep = np.flatnonzero(ok & np.all((uv1 >= 0) & (uv1 <= size), axis=1))[:200]
    uv1 = uv1[keep] + rng.normal(scale=0.7, size=(keep.size, 2))
    out = rng.random(keep.size) < 0.3
    uv1[out] = rng.uniform(0.0, 1.0, (int(out.sum()), 2)) * size
    b0 = cam.unproject(uv0[keep] + rng.normal(scale=0.7, size=(keep.size, 2)))
    b1 = cam.unproject(uv1)
    thr = g.pixel_threshold_to_error(2.0, cam.fx)
    rel = ransac.ransac_relative_translation(b0, b1, R, thr, np.random.default_rng(seed))
    assert rel.ok and math.degrees(math.acos(min(1.0, float(rel.t_C1inC0 @ unit(t))))) < 1.5
    assert rel.inlier_mask[~out].mean() > 0.9 and rel.inlier_mask[out].mean() < 0.1
    pose = ransac.ransac_absolute_pose(b1, X0[keep], R, thr, np.random.default_rng(seed))
    assert pose.ok and not pose.used_p3p and np.linalg.norm(pose.p_CinW - t) < 0.01
    assert pose.inlier_mask[~out].mean() > 0.9 and pose.inlier_mask[out].mean() < 0.1
    tri = g.triangulate_midpoint(b0, b1, R, t, 1.0, 1e-3, thr)
    good = tri.valid & ~out
    assert good.sum() > 0.5 * (~out).sum() and not (tri.valid & out).sum() > 0.05 * out.sum()
    rel_err = np.linalg.norm(tri.points_C0[good] - X0[keep][good], axis=1)
    assert np.median(rel_err / np.linalg.norm(X0[keep][good], axis=1)) < 0.05
